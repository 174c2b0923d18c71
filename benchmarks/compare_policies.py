"""Compare every policy on a suite of roads with standard ride and handling metrics.

Every policy drives the same road realisations (one evaluation seed per road and seed index,
disjoint from the tuning and training seeds); each (policy, road) is run for several seeds and
reported as the mean with a 95 % Student-t confidence interval. All runs of a unit go through
one native vector env. Outputs, written atomically to ``--out`` (default ``runs/compare/``,
untracked; ``--update-reference`` writes the committed reference ``results/compare/`` instead,
with the default options only): ``table.md`` (also printed), ``results.csv`` (every metric, mean and CI per policy and road),
``results.json`` (the same plus the per-seed values and the run's configuration), and PNG plots
(metrics relative to passive 0 A per road, time histories over the 50 mm bump, body-acceleration
PSDs on ISO class C at 72 km/h) when matplotlib is installed.

The limit rows ``limit-wk`` and ``limit-rms`` (``benchmarks.limit``: the offline optimal current
sequence for a_w and for RMS z_s'' on each realisation, replayed through the same env) and each
policy's share of the passive-to-limit gap (``share_of_gap.csv``, ``share_of_gap.png``, a table
in ``table.md``) join with ``--limit on`` (solves what the cache ``--limit-cache`` lacks, over
``--workers`` processes; about 30 min for the whole suite on two cores) and, by default
(``--limit auto``), whenever every solve is already cached; ``--update-reference`` includes
them unless ``--limit off``.

The independent units (a policy on a block of ``--unit-roads`` roads with all its seeds; a limit
solve) run through ``benchmarks.execution.run_units``: here one by one (``--backend serial``, the
default) or as Ray tasks (``--backend ray``: on the cluster at ``--ray-address``, else on a Ray
started here with ``--workers`` CPUs). Either backend writes the same files. Finished units are
kept in ``<out>/units/``, so an interrupted run resumes where it stopped.

    mr-compare-policies [--quick] [--roads iso-C-72 bump-50mm] [--policies skyhook passive-0A]
                        [--seeds 5] [--duration 10] [--out runs/compare | --update-reference]
                        [--limit {auto,on,off}] [--limit-cache runs/limit-cache] [--workers 2]
                        [--backend {serial,ray}] [--ray-address HOST:PORT] [--unit-roads N]
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the relative imports below need the package
    print("run it as `python -m benchmarks.compare_policies` or `mr-compare-policies`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import io
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mr_suspension_env.evaluation import (QUICK_SUITE, RECORD_KEYS, ROAD_SUITE, EvaluationResult, summarise)
from mr_suspension_env.metrics import EPISODE_METRIC_UNITS

from .gap_report import gap_plot, gap_rows, gap_table
from .limit import add_limit_arguments, benchmark_limit, limit_workers
from .execution import EXECUTION_DESTS, add_execution_arguments, execution_options
from .policy_units import run_policies
from .reporting import (RUNS, add_output_arguments, markdown_table, output_folder, provenance, write_atomic,
                        write_csv, write_json)

#: Observation of the benchmark env: what every shipped policy needs (controllers look their
#: signals up by name, so a superset is fine).
BENCHMARK_OBSERVATION = ("deflection", "deflection_rate", "body_vel", "body_acc", "wheel_vel",
                         "current", "tire_deflection")
AGENTS_FOLDER = Path(__file__).resolve().parent.parent / "agents"
#: The shipped agents: each joins the benchmark as a policy named after its folder
#: (``ars_default`` -> ``ars-default``) when its files exist (an SB3 agent's only with
#: stable-baselines3 installed; a linear agent needs nothing beyond numpy).
DEFAULT_AGENT: tuple[Path, ...] = tuple(AGENTS_FOLDER / name for name in
                                        ("ars_default", "ars_preview", "td3_default", "td3_preview",
                                         "sac_warm_skyhook"))
REFERENCE = "passive-0A"
#: Solve figures that describe the run rather than the results: written apart from results.json.
LIMIT_RUN_FIGURES = ("cache_hits", "solved", "workers", "wall_time_s", "solve_time_s")
TABLE_METRICS = ("body_acc_wk_rms", "body_acc_rms", "vdv", "dlc", "deflection_rms", "current_mean")


def agent_folders(agent: Path | Sequence[Path] | None) -> dict[str, Path]:
    """name -> folder of the agents among ``agent`` (one folder or several) whose files exist: the
    linear agents, and the SB3 agents with stable-baselines3 installed; the name is the folder's,
    ``_`` as ``-``."""
    from controllers.linear_agent import is_linear_agent

    folders = [] if agent is None else [agent] if isinstance(agent, (str, Path)) else list(agent)
    sb3 = _have_sb3()
    return {Path(f).name.replace("_", "-"): Path(f) for f in folders
            if is_linear_agent(f) or (sb3 and (Path(f) / "model.zip").exists())}


def policy_factories(agent: Path | Sequence[Path] | None = DEFAULT_AGENT) -> dict[str, Callable[[Any], Any]]:
    """name -> factory(env) of every policy of the benchmark: every controller of
    ``controllers.registry`` with its default gains, and the agents (``agent_folders``)."""
    import controllers as c

    factories: dict[str, Callable[[Any], Any]] = {name: spec.factory()
                                                  for name, spec in c.registry.REGISTRY.items()}
    for name, folder in agent_folders(agent).items():
        factories[name] = lambda env, folder=folder: c.load_agent(env, folder)
    return factories


def _have_sb3() -> bool:
    """Whether stable-baselines3 (the "rl" extra) is installed, to load the shipped agent."""
    from importlib.util import find_spec

    return find_spec("stable_baselines3") is not None


def run(policies: Sequence[str], roads: Sequence[str], n_seeds: int, duration: float,
        progress: bool = True, agent: Path | Sequence[Path] | None = DEFAULT_AGENT, *,
        unit_roads: int | None = None,
        units_folder: Path | None = None, **execution: Any) -> dict[str, EvaluationResult]:
    """Evaluate ``policies`` on ``roads`` (names of ROAD_SUITE); results by policy. The policy x
    road-block units run through ``benchmarks.execution.run_units`` (``execution``: its backend
    keywords; ``units_folder``: where finished units are stored and resumed from)."""
    factories = policy_factories(agent)
    unknown = sorted(set(policies) - set(factories))
    if unknown:
        raise SystemExit(f"unknown policy {unknown}; choose from {sorted(factories)}")
    suite = [case.name for case in ROAD_SUITE]
    unknown = sorted(set(roads) - set(suite))
    if unknown:
        raise SystemExit(f"unknown road {unknown}; choose from {suite}")
    return run_policies(policies, roads, n_seeds, duration, BENCHMARK_OBSERVATION, agent, unit_roads=unit_roads,
                        units_folder=units_folder, progress=progress, **execution)


def _rows(results: dict[str, EvaluationResult]):
    """(policy, road, metric, mean, ci_half_width, relative_to_reference) for every numeric metric."""
    reference = results.get(REFERENCE)
    for name, result in results.items():
        for metric, values in result.metrics.items():
            if metric == "comfort_class":
                continue
            values = values.astype(np.float64)
            for c, road in enumerate(result.cases):
                mean, half = summarise(values[c])
                relative = math.nan
                if reference is not None:
                    ref_mean = float(reference.metrics[metric][c].astype(np.float64).mean())
                    relative = mean / ref_mean if ref_mean != 0 else math.nan
                yield name, road, metric, mean, half, relative


def _fmt(mean: float, half: float) -> str:
    if half <= 1e-9 * abs(mean):  # a deterministic road: every seed gives the same number
        return f"{mean:.3g} ± 0"
    return f"{mean:.3g} ± {half:.2g}"


def table(results: dict[str, EvaluationResult]) -> str:
    """Markdown: a_w per road (mean ± 95 % CI) and a summary relative to passive 0 A."""
    names = list(results)
    cases = next(iter(results.values())).cases
    lines = ["### Wk-weighted RMS body acceleration a_w [m/s^2] (mean ± 95 % CI over seeds)\n"]
    header = ["road", *names]
    rows = []
    for c, road in enumerate(cases):
        row = [road]
        for name in names:
            mean, half = summarise(results[name].metrics["body_acc_wk_rms"][c].astype(np.float64))
            row.append(_fmt(mean, half))
        rows.append(row)
    lines.append(markdown_table(header, rows))
    if REFERENCE in results:
        lines.append(f"\n### Mean over roads of each metric relative to {REFERENCE} (< 1 is better; "
                     "current_mean in A)\n")
        header = ["policy", *TABLE_METRICS]
        rows = []
        ref = results[REFERENCE]
        for name in names:
            row = [name]
            for metric in TABLE_METRICS:
                num = results[name].metrics[metric].astype(np.float64).mean(axis=1)
                den = ref.metrics[metric].astype(np.float64).mean(axis=1)
                if np.all(den == 0):  # e.g. the current of passive 0 A: report the value itself
                    row.append(f"{num.mean():.3g} {EPISODE_METRIC_UNITS[metric]}")
                    continue
                with np.errstate(divide="ignore", invalid="ignore"):
                    ratio = np.where(den != 0, num / den, np.nan)
                row.append(f"{np.nanmean(ratio):.3f}")
            rows.append(row)
        lines.append(markdown_table(header, rows))
    return "".join(lines)


def write_outputs(results: dict[str, EvaluationResult], out: Path, config: dict[str, Any],
                  limit: dict[str, Any] | None = None) -> str:
    """Write the tables, CSV, JSON and plots; with the limit rows in ``results`` also each
    policy's share of the passive-to-limit gap (``share_of_gap.csv``, ``share_of_gap.png``)
    and ``limit``, the solve figures: in results.json those that do not depend on the run (the
    Ray and serial backends, a cold and a warm cache write the same file), the run's own (cache
    hits, solves, workers, wall times) in ``limit_run.json``."""
    out.mkdir(parents=True, exist_ok=True)
    rows = list(_rows(results))
    write_csv(out / "results.csv", ["policy", "road", "metric", "mean", "ci95_half_width",
                                    f"relative_to_{REFERENCE}"], rows)
    payload = {
        "config": provenance(config),
        "metric_units": EPISODE_METRIC_UNITS,
        "policies": {name: {"cases": list(r.cases), "seeds": r.seeds.tolist(),
                            "metrics": {k: v.tolist() for k, v in r.metrics.items()}}
                     for name, r in results.items()},
        "summary": [dict(zip(("policy", "road", "metric", "mean", "ci95_half_width", "relative"), row))
                    for row in rows],
    }
    if limit is not None:
        payload["limit"] = {k: v for k, v in limit.items() if k not in LIMIT_RUN_FIGURES}
        write_json(out / "limit_run.json", {k: v for k, v in limit.items() if k in LIMIT_RUN_FIGURES})
        write_csv(out / "share_of_gap.csv", ["policy", "road", "metric", "share_mean", "ci95_half_width"],
                  gap_rows(results, REFERENCE))
    write_json(out / "results.json", payload)
    text = table(results) + gap_table(results, REFERENCE)
    write_atomic(out / "table.md", text)
    _plots(results, out)
    gap_plot(results, REFERENCE, out)
    return text


def _plots(results: dict[str, EvaluationResult], out: Path) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    from scipy.signal import welch

    names = list(results)
    cases = list(next(iter(results.values())).cases)

    def save(fig, name: str) -> None:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
        plt.close(fig)
        write_atomic(out / name, buffer.getvalue())

    if REFERENCE in results:
        fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
        for ax, metric in zip(axes, ("body_acc_wk_rms", "dlc", "deflection_rms")):
            ref = results[REFERENCE].metrics[metric].astype(np.float64).mean(axis=1)
            for name in names:
                ax.plot(cases, results[name].metrics[metric].astype(np.float64).mean(axis=1) / ref,
                        marker="o", label=name)
            ax.axhline(1.0, color="k", lw=0.8)
            ax.set_ylabel(f"{metric} / {REFERENCE}")
        axes[-1].tick_params(axis="x", rotation=60)
        axes[0].legend(ncol=4, fontsize=7)
        fig.tight_layout()
        save(fig, "relative_to_passive.png")
    if "bump-50mm" in cases:
        c = cases.index("bump-50mm")
        fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
        for name in names:
            rec = results[name].records
            steps = rec["body_acc"].shape[0]
            t = np.arange(1, steps + 1) * results[name].control_dt
            window = (t > 0.5) & (t < 3.0)
            for ax, key, unit in zip(axes, ("body_acc", "deflection", "tire_force", "current"),
                                     ("m/s^2", "m", "N", "A")):
                ax.plot(t[window], rec[key][window, c, 0], label=name, lw=1)
                ax.set_ylabel(f"{key} [{unit}]")
        axes[-1].set_xlabel("time [s]")
        axes[0].legend(ncol=4, fontsize=7)
        fig.tight_layout()
        save(fig, "bump_time_histories.png")
    if "iso-C-72" in cases:
        c = cases.index("iso-C-72")
        fig, ax = plt.subplots(figsize=(8, 5))
        for name in names:
            acc = results[name].records["body_acc"][:, c, :]
            fs = 1.0 / results[name].control_dt
            f, p = welch(acc.T, fs=fs, nperseg=min(512, acc.shape[0]))
            ax.loglog(f[1:], p.mean(axis=0)[1:], label=name, lw=1)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("body acceleration PSD [(m/s^2)^2/Hz]")
        ax.legend(ncol=3, fontsize=7)
        fig.tight_layout()
        save(fig, "body_acc_psd.png")


def main(argv: Sequence[str] | None = None) -> None:
    """The ``mr-compare-policies`` command (see the module docstring)."""
    cli(argv)


def cli(argv: Sequence[str] | None = None) -> dict[str, EvaluationResult]:
    """Parse ``argv``, run, write the outputs; return the results by policy."""
    parser = argparse.ArgumentParser(prog="mr-compare-policies", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 roads, 2 seeds, 4 policies")
    parser.add_argument("--roads", nargs="+", help="road names (default: the whole suite)")
    parser.add_argument("--policies", nargs="+", help="policy names (default: all)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per road (default 5, quick 2)")
    parser.add_argument("--duration", type=float, default=10.0, help="episode length [s] (default 10)")
    add_output_arguments(parser, "compare")
    parser.add_argument("--agent", type=Path, nargs="+", default=list(DEFAULT_AGENT),
                        help="agent folders, SB3 or linear (default: the shipped ones in agents/)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_limit_arguments(parser)
    add_execution_arguments(parser, workers=False)  # --workers is the limit's: CPUs of a local run
    parser.add_argument("--unit-roads", type=int, default=None, metavar="N",
                        help="road cases per unit of work (default: all of a policy's in one unit, "
                             "fastest per core; 1: one unit per policy x road, most parallel)")
    args = parser.parse_args(argv)
    out = output_folder(parser, args, "compare", ignore=("no_progress", "limit", "limit_cache", "workers",
                                                         *EXECUTION_DESTS, "unit_roads"))
    if args.ray_address is not None and args.workers is not None:
        parser.error("--workers sets the processes or the CPUs of a Ray started here; a cluster at "
                     "--ray-address has its own CPUs: drop --workers")
    workers = limit_workers(parser, args)
    execution = execution_options(parser, args)
    if args.unit_roads is not None and args.unit_roads < 1:
        parser.error(f"--unit-roads must be >= 1, got {args.unit_roads}")
    # finished units, for a resumed run (runs/, never the committed reference folder)
    units_folder = (RUNS / "compare" if args.update_reference else out) / "units"
    roads = args.roads or [case.name for case in (QUICK_SUITE if args.quick else ROAD_SUITE)]
    from controllers import registry

    optional = set(registry.names(optional=True))  # run only when named (MPC: slow)
    all_policies = [name for name in policy_factories(args.agent) if name not in optional]
    missing = [folder.name for folder in DEFAULT_AGENT if folder.name.replace("_", "-") not in all_policies]
    if args.update_reference and missing:
        raise SystemExit(f"mr-compare-policies: --update-reference needs the shipped agents {missing} and "
                         "stable-baselines3 (the rl extra), so that they stay in the reference results/compare/")
    policies = args.policies or (["passive-0A", "passive-3A", "skyhook", "sensitivity"] if args.quick
                                 else all_policies)
    n_seeds = args.seeds or (2 if args.quick else 5)
    start = time.perf_counter()
    results = run(policies, roads, n_seeds, args.duration, progress=not args.no_progress, agent=args.agent,
                  unit_roads=args.unit_roads, units_folder=units_folder, **execution)
    # the reference holds the limit rows unless --limit off; elsewhere auto adds them from a warm cache
    limit_mode = "on" if args.update_reference and args.limit == "auto" else args.limit
    suite = {case.name: (i, case) for i, case in enumerate(ROAD_SUITE)}
    bounds, limit, note = benchmark_limit(limit_mode, [suite[r][1] for r in roads], [suite[r][0] for r in roads],
                                          n_seeds, args.duration, args.limit_cache, workers,
                                          {"observation": BENCHMARK_OBSERVATION}, RECORD_KEYS,
                                          execution=execution)
    results.update(bounds)
    config = {"roads": roads, "policies": policies, "seeds_per_road": n_seeds, "duration": args.duration,
              "quick": args.quick, "observation": list(BENCHMARK_OBSERVATION), "limit": limit_mode}
    text = write_outputs(results, out, config, limit)
    print(text)
    print(note)
    print(f"{len(policies)} policies x {len(roads)} roads x {n_seeds} seeds in "
          f"{time.perf_counter() - start:.1f} s; files in {out}/")
    return results


if __name__ == "__main__":
    main()
