"""An ablation study of SB3 runs: their learning curves on one plot and one table, beside an ARS
agent's curve on the same training-evaluation roads.

Each run is an ``mr-train-agent`` run folder (its ``training.json``); the first is the baseline
and every other row names the options where its configuration differs from the baseline's. The
a_w column at each step count is the run's held-out evaluation (the training distribution, the
run's training-evaluation seeds: every run of the same run seed and number of evaluation cars
drives the same roads, as does an ARS run of that seed).

    python -m benchmarks.train.sb3.ablations --run baseline=runs/agent/sb3_preview/seed-0 \\
        --run "log std -4=runs/exp/std4" --ars agents/ars_preview --out runs/ablations
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.cli import Parser, UsageError, guarded
from benchmarks.reporting import RUNS, display_path, markdown_table, write_atomic
from benchmarks.train.run_folder import RUN_RECORD, config_differences
from controllers.agents.folder import read_json_object

__all__ = ["Curve", "read_run", "read_ars", "ablation_table", "plot_curves", "main"]

#: Options that name a run rather than change what it learns.
_NAMING = ("seed", "total_steps", "eval_freq", "checkpoint_freq")
Curve = dict[str, Any]


def _record(path: Path, keys: Sequence[str]) -> dict[str, Any]:
    """The run record ``path``, holding ``keys`` (``read_json_object``'s checks: a malformed file
    is one line naming it)."""
    if not path.is_file():
        raise UsageError(f"{path} not found: give a finished run's folder")
    return read_json_object(path, keys)


def read_run(label: str, folder: Path) -> Curve:
    """The curve of an ``mr-train-agent`` run: env steps, mean held-out a_w, config, wall time."""
    record = _record(folder / RUN_RECORD, ("config", "evaluations", "wall_time_s", "steps_per_s"))
    evaluations = record.get("evaluations") or {}
    a_w = evaluations.get("a_w")
    if not a_w:
        raise UsageError(f"{folder / RUN_RECORD} holds no held-out a_w evaluations (a run with --eval-freq 0?)")
    steps = evaluations["timesteps"][-len(a_w):]
    return {"label": label, "steps": [int(s) for s in steps], "a_w": [float(np.mean(r)) for r in a_w],
            "config": record["config"], "minutes": record["wall_time_s"] / 60.0, "steps_per_s": record["steps_per_s"],
            "reference": record.get("reference_a_w", {}), "source": display_path(folder)}


def read_ars(folder: Path) -> Curve:
    """The curve of a shipped ARS agent (its ``training.json``)."""
    record = _record(folder / "training.json", ("curve", "wall_time_s", "env_steps_per_s"))
    curve = record["curve"]
    if not isinstance(curve, Mapping) or "a_w" not in curve:
        raise UsageError(f"{folder / 'training.json'} holds no ARS learning curve")
    return {"label": f"{folder.name} (ARS)", "steps": [int(s) for s in curve["env_steps"]],
            "a_w": [float(v) for v in curve["a_w"]], "minutes": record["wall_time_s"] / 60.0,
            "steps_per_s": record["env_steps_per_s"], "reference": record.get("reference_a_w", {}),
            "source": display_path(folder)}


def _at(curve: Curve, steps: int) -> str:
    """The curve's a_w at the last evaluation at or before ``steps`` (within 5 %)."""
    done = [(s, a) for s, a in zip(curve["steps"], curve["a_w"], strict=True) if s <= steps]
    if not done or done[-1][0] < 0.95 * steps:
        return ""
    return f"{done[-1][1]:.4f}"


def ablation_table(runs: Sequence[Curve], ars: Curve | None, checkpoints: Sequence[int]) -> str:
    """Markdown: per run, the options that differ from the first run's and its a_w at ``checkpoints``."""
    base = runs[0]["config"]
    header = ["run", "options (against the first run)", *(f"a_w at {s / 1e6:g} M" for s in checkpoints),
              "final a_w", "env steps", "min", "env steps/s"]
    rows = []
    for curve in [*runs, *([ars] if ars else [])]:
        differences = "" if "config" not in curve else "; ".join(
            config_differences(base, curve["config"], ignore=_NAMING)) or "(baseline)"
        rows.append([curve["label"], differences.replace("|", "/") if curve is not ars else "ARS, its preset",
                     *(_at(curve, s) for s in checkpoints), f"{curve['a_w'][-1]:.4f}", f"{curve['steps'][-1]:,}",
                     f"{curve['minutes']:.1f}", f"{curve['steps_per_s']:,.0f}"])
    reference = runs[0]["reference"]
    note = "".join(f"; {name} {value:.4f}" for name, value in reference.items())
    return (markdown_table(header, rows) + f"\nMean a_w [m/s^2] on the runs' training-evaluation roads (16 cars, "
            f"10 s, deterministic policy){note} on the same roads. Sources: "
            + ", ".join(f"{c['label']}: {c['source']}" for c in [*runs, *([ars] if ars else [])]) + ".\n")


def plot_curves(path: Path, runs: Sequence[Curve], ars: Curve | None, title: str) -> bool:
    """PNG of every curve against env steps (log scale), the reference laws as lines; False
    without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    def trained(curve: Curve) -> tuple[list[int], list[float]]:  # the log axis has no step 0
        kept = [(s, a) for s, a in zip(curve["steps"], curve["a_w"], strict=True) if s > 0]
        return [s for s, _ in kept], [a for _, a in kept]

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for curve in runs:
        ax.plot(*trained(curve), "o-", ms=3, label=curve["label"])
    if ars:
        ax.plot(*trained(ars), "k^-", ms=4, label=ars["label"])
    for (name, value), color in zip(runs[0]["reference"].items(), ("r", "g"), strict=False):
        ax.axhline(value, color=color, linestyle=":", label=name)
    ax.set_xscale("log")
    ax.set_xlim(5e5, None)  # from the first trained evaluations on
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean a_w [m/s^2] (training-evaluation roads)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def _label_and_folder(text: str) -> tuple[str, Path]:
    label, sep, folder = text.partition("=")
    if not sep or not label.strip() or not folder.strip():
        raise UsageError(f"--run takes LABEL=FOLDER, got {text!r}")
    return label.strip(), Path(folder.strip())


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m benchmarks.train.sb3.ablations", description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="append", required=True, metavar="LABEL=FOLDER",
                        help="an mr-train-agent run folder (the first is the baseline)")
    parser.add_argument("--ars", type=Path, default=None, help="an ARS agent folder whose curve to add")
    parser.add_argument("--checkpoints", default="2048000,6144000,12288000",
                        help="env step counts of the table's a_w columns (comma-separated)")
    parser.add_argument("--title", default="SB3 ablations", help="the plot's title")
    parser.add_argument("--out", type=Path, default=RUNS / "ablations", help="folder of ablations.md and .png")
    args = parser.parse_args(argv)

    def run() -> int:
        try:
            checkpoints = [int(float(s)) for s in args.checkpoints.split(",") if s.strip()]
        except ValueError:
            raise UsageError(f"--checkpoints takes comma-separated step counts, got {args.checkpoints!r}") from None
        runs = [read_run(*_label_and_folder(text)) for text in args.run]
        ars = read_ars(args.ars) if args.ars else None
        args.out.mkdir(parents=True, exist_ok=True)
        table = ablation_table(runs, ars, checkpoints)
        write_atomic(args.out / "ablations.md", table)
        plotted = plot_curves(args.out / "ablations.png", runs, ars, args.title)
        print(table)
        print(f"wrote {display_path(args.out / 'ablations.md')}" + (" and ablations.png" if plotted else ""))
        return 0

    return guarded(parser.prog, run)


if __name__ == "__main__":
    sys.exit(main())
