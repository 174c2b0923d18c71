"""Training sweeps on Ray Tune: seeds and a few hyperparameters as trials, each an SB3 run.

Each trial is one ``mr-train-agent`` run (``benchmarks.train.sb3.cli.main``) with its seed and
hyperparameters, in its own folder ``<out>/trials/<name>/`` (the name comes from the trial's
configuration, so a restored sweep finds it again). The run is trained in ``--chunks`` sessions
(``--resume`` up to k / chunks of ``--total-steps``); after each, the trial reports the last
held-out evaluation's mean reward and hands the run folder to Tune as its checkpoint. Tune keeps
the sweep's state in ``<out>/tune/``: ``--resume`` restores an interrupted sweep, finished trials
are not rerun and an unfinished one continues from its last checkpoint (copied back into its
folder when it restarts elsewhere). ASHA (``--asha``) stops poor trials after a chunk.

    mr-train-sweep --seeds 0 1 2 --grid learning_rate=3e-4,1e-3 \\
        [--chunks 4] [--total-steps N] [--out runs/sweep] [--resume] [--asha] \\
        [--ray-address HOST:PORT] [--workers N] -- [mr-train-agent options, e.g. --algo ppo]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from benchmarks.cli import Parser, check_distinct, count, guarded, UsageError
from benchmarks.execution.ray_backend import connect, require_ray
from benchmarks.train.sb3.cli import main as train
from benchmarks.reporting import RUNS, markdown_table, write_atomic, write_json

__all__ = ["parse_grid", "trial_name", "trial", "sweep", "cli", "main"]

#: The metric every trial reports: the mean reward of its last held-out evaluation.
METRIC = "eval_reward"


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["learning_rate=3e-4,1e-3", ...]`` -> {name: values} (numbers where they parse)."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or not name or not values:
            raise ValueError(f"--grid takes NAME=V1,V2,... (a mr-train-agent hyperparameter flag), got {item!r}")
        parsed: list[Any] = []
        for text in values.split(","):
            try:
                parsed.append(int(text) if text.lstrip("-").isdigit() else float(text))
            except ValueError:
                parsed.append(text)
        grid[name.replace("-", "_")] = parsed
    return grid


def trial_name(config: Mapping[str, Any]) -> str:
    """A folder name from a trial's configuration (stable across restores)."""
    return "_".join(f"{key}={config[key]}" for key in sorted(config)).replace("/", "_")


def _flags(config: Mapping[str, Any]) -> list[str]:
    return [part for key, value in sorted(config.items()) for part in (f"--{key.replace('_', '-')}", str(value))]


def _eval_reward(folder: Path) -> float:
    """The mean reward of the run's last held-out evaluation (NaN before the first)."""
    record = json.loads((folder / "training.json").read_text())
    evaluations = record.get("evaluations") or {}
    results = evaluations.get("results") or []
    if not results:
        return float("nan")
    last = results[-1]
    return float(sum(last) / len(last)) if isinstance(last, list) else float(last)


def trial(config: dict[str, Any], out: str, base: list[str], total_steps: int, chunks: int) -> None:
    """One Tune trial: ``chunks`` sessions of ``mr-train-agent`` in ``out/trials/<name>``, each
    reported with the run folder as the checkpoint."""
    from ray import tune

    folder = Path(out) / "trials" / trial_name(config)
    restored = tune.get_checkpoint()
    start = 0
    if restored is not None:
        with restored.as_directory() as directory:
            saved = json.loads((Path(directory) / "training.json").read_text())
            start = int(saved.get("timesteps", 0))
            if not (folder / "training.json").exists() or json.loads(
                    (folder / "training.json").read_text()).get("timesteps", -1) < start:
                shutil.copytree(directory, folder, dirs_exist_ok=True)  # restarted on another node
    step = total_steps // chunks
    for k in range(1, chunks + 1):
        target = total_steps if k == chunks else k * step
        if target <= start:
            continue
        argv = [*base, *_flags(config), "--out", str(folder), "--total-steps", str(target),
                "--checkpoint-freq", str(step), "--eval-freq", str(step), "--max-minutes", "0",
                "--no-progress-bar", "--verbose", "0", "--resume"]
        status = train(argv)
        if status != 0:
            raise RuntimeError(f"mr-train-agent stopped with status {status} in {folder}")
        tune.report({METRIC: _eval_reward(folder), "timesteps": target, "chunk": k},
                    checkpoint=tune.Checkpoint.from_directory(str(folder)))


def sweep(grid: Mapping[str, Sequence[Any]], seeds: Sequence[int], base: Sequence[str], out: Path, *,
          total_steps: int, chunks: int = 4, asha: bool = False, resume: bool = False,
          ray_address: str | None = None, num_cpus: int | None = None) -> list[dict[str, Any]]:
    """Run (or ``resume``) the sweep: every seed x grid point as a trial; its rows (config,
    last metric, steps) sorted by config."""
    if chunks < 1 or total_steps < chunks:
        raise ValueError(f"need chunks >= 1 and total_steps >= chunks, got {chunks} and {total_steps}")
    if not seeds:
        raise ValueError("give at least one seed (--seeds 0 1 ...)")
    require_ray()
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    connect(ray_address, None if ray_address else num_cpus)
    out = Path(out).resolve()
    trainable = tune.with_resources(tune.with_parameters(trial, out=str(out), base=list(base),
                                                         total_steps=total_steps, chunks=chunks), {"cpu": 1})
    path = out / "tune" / "sweep"
    if resume and tune.Tuner.can_restore(str(path)):
        tuner = tune.Tuner.restore(str(path), trainable, resume_errored=True)
    else:
        space = {"seed": tune.grid_search(list(seeds)), **{k: tune.grid_search(list(v)) for k, v in grid.items()}}
        scheduler = (ASHAScheduler(time_attr="chunk", max_t=chunks, grace_period=1, reduction_factor=2)
                     if asha and chunks > 1 else None)
        tuner = tune.Tuner(trainable, param_space=space,
                           tune_config=tune.TuneConfig(metric=METRIC, mode="max", scheduler=scheduler,
                                                       trial_dirname_creator=lambda t: f"trial_{t.trial_id}"),
                           run_config=tune.RunConfig(name="sweep", storage_path=str(out / "tune"), verbose=0,
                                                     checkpoint_config=tune.CheckpointConfig(num_to_keep=2)))
    results = tuner.fit()
    rows = []
    for result in results:
        if result.error is not None:
            raise RuntimeError(f"trial {trial_name(result.config)} failed: {result.error}")
        rows.append({"trial": trial_name(result.config), "config": dict(result.config),
                     METRIC: float(result.metrics.get(METRIC, float("nan"))),
                     "timesteps": int(result.metrics.get("timesteps", 0))})
    return sorted(rows, key=lambda row: row["trial"])


def main(argv: Sequence[str] | None = None) -> None:
    """The ``mr-train-sweep`` command (see the module docstring)."""
    guarded("mr-train-sweep", lambda: cli(argv))


def cli(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Parse ``argv`` (``--`` then mr-train-agent options), run the sweep, write sweep.json/.md."""
    parser = Parser(prog="mr-train-sweep", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=count(0), nargs="+", default=[0], help="run seeds (default 0)")
    parser.add_argument("--grid", nargs="*", default=[], metavar="NAME=V1,V2",
                        help="hyperparameter values (mr-train-agent flags, e.g. learning_rate=3e-4,1e-3)")
    parser.add_argument("--total-steps", type=count(1), default=200_000, help="env steps per trial (default 200,000)")
    parser.add_argument("--chunks", type=count(1), default=4, help="sessions (reports, checkpoints) per trial (default 4)")
    parser.add_argument("--asha", action="store_true", help="stop poor trials early (ASHA over the chunks)")
    parser.add_argument("--out", type=Path, default=RUNS / "sweep", help="output folder (default runs/sweep/)")
    parser.add_argument("--resume", action="store_true", help="restore an interrupted sweep from <out>/tune/")
    parser.add_argument("--ray-address", default=None, metavar="HOST:PORT", help="join this Ray cluster")
    parser.add_argument("--workers", type=count(1), default=None, help="CPUs of a Ray started here (default: all)")
    raw = sys.argv[1:] if argv is None else list(argv)
    base = raw[raw.index("--") + 1:] if "--" in raw else []
    args = parser.parse_args(raw[:raw.index("--")] if "--" in raw else raw)
    if args.ray_address is not None and args.workers is not None:
        parser.error("--workers sets up a local Ray; drop it with --ray-address")
    try:
        check_distinct("--seeds", args.seeds)
    except UsageError as error:
        parser.error(str(error))
    try:
        grid = parse_grid(args.grid)
    except ValueError as error:
        parser.error(str(error))
    clash = sorted({"seed", "out", "total_steps", "resume"} & set(grid))
    if clash:
        parser.error(f"{clash} are set by the sweep itself; use --seeds, --out, --total-steps, --resume")
    rows = sweep(grid, args.seeds, base, args.out, total_steps=args.total_steps, chunks=args.chunks,
                 asha=args.asha, resume=args.resume, ray_address=args.ray_address, num_cpus=args.workers)
    write_json(args.out / "sweep.json", {"grid": grid, "seeds": args.seeds, "base": base, "trials": rows,
                                         "total_steps": args.total_steps, "chunks": args.chunks})
    text = "# Training sweep\n\n" + markdown_table(
        ["trial", METRIC, "env steps"], [[r["trial"], f"{r[METRIC]:.2f}", f"{r['timesteps']:,}"] for r in rows])
    write_atomic(args.out / "sweep.md", text)
    print(text)
    return rows


if __name__ == "__main__":
    main()
