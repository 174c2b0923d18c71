"""Wall time of the offline optimal bound on the benchmark's road suite, solved in parallel.

Solves the limit rows of ``mr-compare-policies`` (one NLP per road realisation and objective,
on the evaluation seeds; deterministic roads once) over ``--workers`` processes (or on Ray), into the same
content-keyed cache (default ``runs/limit-cache/``), so that a later ``mr-compare-policies``
reads them instantly. Reports the wall time of the run, each objective's per-solve times
(the solves of this run; cached ones are read, not timed), IPOPT's statuses, and the wall time
projected for the whole 19-road x 5-seed suite from the measured mean per-solve times.

    python -m benchmarks.limit [--roads iso-C-72 bump-50mm] [--seeds 5] [--duration 10]
                                     [--workers 2] [--limit-cache runs/limit-cache]
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the package is not importable
    print("run it as `python -m benchmarks.limit`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mr_suspension_env.suites import ROAD_SUITE

from benchmarks.cli import Parser, count, guarded, positive_float
from benchmarks.execution.runner import add_execution_arguments, execution_from_args
from benchmarks.limit.rows import add_limit_arguments, solve_limits, suite_units
from benchmarks.limit.units import LIMIT_ROWS, LimitCache


def projection(per_solve: dict[str, list[float]], counts: dict[str, int], workers: int) -> float:
    """Wall time [s] of ``counts[objective]`` solves at the measured mean per-solve times,
    spread evenly over ``workers`` (NaN for an objective without a measured solve)."""
    total = sum(counts[objective] * (float(np.mean(times)) if times else math.nan)
                for objective, times in per_solve.items())
    return total / workers


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The limit suite's command (see the module docstring)."""
    return guarded("python -m benchmarks.limit", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> dict[str, Any]:
    parser = Parser(prog="python -m benchmarks.limit", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--roads", nargs="+", help="road names (default: the whole suite)")
    parser.add_argument("--seeds", type=count(1), default=5, help="seeds per road (default 5)")
    parser.add_argument("--duration", type=positive_float, default=10.0, help="episode length [s] (default 10)")
    add_limit_arguments(parser)
    add_execution_arguments(parser)
    args = parser.parse_args(argv)
    execution = execution_from_args(parser, args)
    suite = {case.name: (i, case) for i, case in enumerate(ROAD_SUITE)}
    roads = args.roads or list(suite)
    unknown = sorted(set(roads) - set(suite))
    if unknown:
        parser.error(f"--roads: unknown road {unknown}; choose from {list(suite)}")
    cases, indices = [suite[r][1] for r in roads], [suite[r][0] for r in roads]
    units = suite_units(cases, indices, args.seeds, args.duration)
    _, figures = solve_limits(units, LimitCache(args.limit_cache), execution)
    print(f"{len(roads)} roads x {args.seeds} seeds x {len(LIMIT_ROWS)} objectives, {args.duration:g} s: "
          f"{figures['distinct']} distinct solves ({figures['solved']} solved, {figures['cache_hits']} "
          f"cached) in {figures['wall_time_s']:.1f} s on {execution.location}")
    for objective, times in figures["solve_time_s"].items():
        if times:
            print(f"  {objective}: per solve mean {np.mean(times):.1f} s, median {np.median(times):.1f} s, "
                  f"max {np.max(times):.1f} s over {len(times)} solves (times as recorded when solved)")
    bad = figures["unsuccessful"]
    print(f"  IPOPT: {len(bad)} unsuccessful solves" + (f" ({sorted(set(bad))})" if bad else ""))
    random_cases = sum(case.random for case in ROAD_SUITE)
    per_objective = random_cases * 5 + (len(ROAD_SUITE) - random_cases)
    full = projection(figures["solve_time_s"], {o: per_objective for o in LIMIT_ROWS.values()}, execution.processes)
    print(f"  projected full suite ({len(ROAD_SUITE)} roads x 5 seeds, {2 * per_objective} solves) at "
          f"these per-solve times on {execution.processes} workers: {full / 60:.0f} min")
    return {**figures, "projected_full_suite_s": full}


if __name__ == "__main__":
    main()
