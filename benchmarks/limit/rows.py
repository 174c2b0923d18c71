"""The offline optimal bound as benchmark rows: solved per road realisation, cached, replayed.

For every road realisation a benchmark drives (the same evaluation seeds as the policies) and
every objective, a :class:`~benchmarks.limit.units.LimitUnit` finds the current sequence that
minimises that episode metric. One solve per objective: the a_w-optimal sequence is not the
z_s''-optimal one, so the ``limit-wk`` row (objective body_acc_wk_rms) bounds a_w and the
``limit-rms`` row (objective body_acc_rms) bounds RMS z_s''. Deterministic roads are solved once
(every seed drives the same road). The sequences are then played open loop
(``OpenLoopPolicy``) through the same native vector env as the policies, so the limit is scored
exactly as they are; the replay must reproduce the optimiser's objective to 1e-6 relative.

Horizon: each episode is one NLP over its whole length (``window`` None): at the benchmark's
10 s that is one solve of 12-30 s on one core, and windows would only add the overlap's work
and a heuristic's loss. ``LimitUnit.window``/``overlap`` solve longer episodes in windows.
The bound is unconstrained (no DLC or stroke limit): the pure comfort limit of the damper.
The solves of a run are independent units (``run_units``, marked long: a serial execution
spreads them over its worker processes).
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers import OpenLoopPolicy
from mr_suspension_env.evaluation import EvaluationResult, evaluate_policy_on_suite
from mr_suspension_env.seeds import evaluation_seed
from mr_suspension_env.suites import RoadCase

from benchmarks.execution.runner import Execution, run_units
from benchmarks.limit.units import (DEFAULT_CACHE, LIMIT_ROWS, LimitCache, LimitSolution, LimitUnit, as_arrays,
                                    from_arrays, replay_tolerance, solved_arrays)

__all__ = ["solve_limits", "suite_units", "limit_results", "add_limit_arguments", "cached", "benchmark_limit"]


def _solved_by(solve: Callable[[LimitUnit], LimitSolution], unit: LimitUnit) -> dict[str, Any]:
    """``solve(unit)`` as the arrays the cache stores."""
    return as_arrays(solve(unit))


def solve_limits(units: Sequence[LimitUnit], cache: LimitCache, execution: Execution = Execution(),
                 solve: Callable[[LimitUnit], LimitSolution] | None = None
                 ) -> tuple[list[LimitSolution], dict[str, Any]]:
    """The solution of every unit (in order), read from ``cache`` or solved (each distinct key
    once, on ``execution``; ``solve`` replaces ``solve_unit``, e.g. in tests) and stored; and the
    run's figures (cache hits, solves, wall time)."""
    started = time.perf_counter()
    keys = [unit.key() for unit in units]
    first = {key: unit for key, unit in zip(reversed(keys), reversed(units))}
    # the Wk problems are the longest: start them first so that the workers finish together
    distinct = sorted(dict.fromkeys(keys), key=lambda key: first[key].objective != "body_acc_wk_rms")
    loaded = cache.loaded
    fn = solved_arrays if solve is None else functools.partial(_solved_by, solve)
    arrays = run_units(fn, [first[key] for key in distinct], execution, long=True, store=cache, keys=distinct)
    hits = cache.loaded - loaded
    found = {key: from_arrays(data) for key, data in zip(distinct, arrays)}
    solved = list(found.values())
    figures = {"units": len(units), "distinct": len(distinct), "cache_hits": hits,
               "solved": len(distinct) - hits, "workers": execution.location,
               "wall_time_s": time.perf_counter() - started,
               "unsuccessful": [s.status for s in solved if not s.success],
               "solve_time_s": {objective: [s.wall_time for s in solved if s.objective == objective]
                                for objective in LIMIT_ROWS.values()}}
    return [found[key] for key in keys], figures


def suite_units(cases: Sequence[RoadCase], case_indices: Sequence[int], n_seeds: int, duration: float,
                objectives: Sequence[str] = tuple(LIMIT_ROWS.values()), **settings: Any) -> list[LimitUnit]:
    """The units of a benchmark run, objective-major then case-major then seed-major, on the
    evaluation seeds the policies drive (``evaluation_seed``); ``settings`` are LimitUnit's."""
    return [LimitUnit(case.road, evaluation_seed(index, k), objective, duration, **settings)
            for objective in objectives for case, index in zip(cases, case_indices) for k in range(n_seeds)]


def limit_results(cases: Sequence[RoadCase], case_indices: Sequence[int], n_seeds: int, duration: float,
                  cache: LimitCache, execution: Execution = Execution(),
                  env_kwargs: Mapping[str, Any] | None = None, record: Sequence[str] = (),
                  rows: Mapping[str, str] = LIMIT_ROWS,
                  **settings: Any) -> tuple[dict[str, EvaluationResult], dict[str, Any]]:
    """The limit rows (``rows``: name -> objective) of a run, as the policies' results: each
    row's sequences replayed through one native vector env on the same realisations. Checks
    that the replay reproduces each solve's objective to ``replay_tolerance``; returns the
    results by row name and the solve figures."""
    env_kwargs = {**dict(env_kwargs or {}), "duration": duration}
    for name in ("sim_dt", "control_dt", "params", "damper"):
        if name in settings:
            env_kwargs[name] = settings[name]
    units = suite_units(cases, case_indices, n_seeds, duration, tuple(rows.values()), **settings)
    solutions, figures = solve_limits(units, cache, execution)
    per_row = len(cases) * n_seeds
    results: dict[str, EvaluationResult] = {}
    worst = 0.0
    for r, (name, objective) in enumerate(rows.items()):
        chosen = solutions[r * per_row:(r + 1) * per_row]
        currents = np.stack([s.currents for s in chosen])
        result = evaluate_policy_on_suite(lambda env, u=currents: OpenLoopPolicy(env, u), name=name,
                                          cases=cases, n_seeds=n_seeds, env_kwargs=env_kwargs,
                                          case_indices=case_indices, record=record)
        replayed = result.metrics[objective].astype(np.float64).ravel() ** 2
        expected = np.array([s.value for s in chosen])
        error = float(np.max(np.abs(replayed - expected) / expected))
        if not error <= replay_tolerance:
            raise RuntimeError(f"{name}: the env's replay differs from the optimiser's objective by "
                               f"{error:.2e} relative (> {replay_tolerance:g}); delete the stale cache "
                               f"{cache.folder} and rerun")
        worst = max(worst, error)
        results[name] = result
    figures["replay_max_relative_error"] = worst
    return results, figures


def add_limit_arguments(parser: argparse.ArgumentParser, default: str = "auto") -> None:
    """``--limit {auto,on,off}`` and ``--limit-cache`` on a benchmark's parser (the solves run on
    the command's execution: ``--workers`` processes here, or Ray)."""
    parser.add_argument("--limit", choices=("auto", "on", "off"), default=default,
                        help="the offline optimal bound rows: on (solve what the cache lacks), off, or "
                             "auto (only if every solve is cached) (default %(default)s)")
    parser.add_argument("--limit-cache", type=Path, default=DEFAULT_CACHE,
                        help=f"folder of the cached solves (default {DEFAULT_CACHE.as_posix()}/, untracked)")


def cached(units: Sequence[LimitUnit], cache: LimitCache) -> tuple[int, int]:
    """(distinct solves cached, distinct solves) of ``units``."""
    keys = set(unit.key() for unit in units)
    return sum(cache.has(key) for key in keys), len(keys)


def benchmark_limit(mode: str, cases: Sequence[RoadCase], case_indices: Sequence[int], n_seeds: int,
                    duration: float, cache_folder: Path | str = DEFAULT_CACHE, execution: Execution = Execution(),
                    env_kwargs: Mapping[str, Any] | None = None, record: Sequence[str] = (),
                    rows: Mapping[str, str] = LIMIT_ROWS, **settings: Any) -> tuple[dict[str, EvaluationResult], dict[str, Any] | None, str]:
    """The limit rows of a benchmark run for ``mode`` "on" (solve what the cache lacks), "off",
    or "auto" (only when every solve is cached, so the run stays fast): (results by row name,
    the solve figures or None, a one-line note on what was done). ``rows`` and ``settings``
    as in ``limit_results``."""
    if mode not in ("auto", "on", "off"):
        raise ValueError(f"mode must be 'auto', 'on' or 'off', got {mode!r}")
    if mode == "off":
        return {}, None, "limit rows off (--limit off)"
    try:
        import casadi  # noqa: F401
    except ImportError:
        if mode == "on":
            raise SystemExit('--limit on needs CasADi: pip install "mr-suspension-env[optimal]"') from None
        return {}, None, 'limit rows skipped: CasADi is not installed (pip install "mr-suspension-env[optimal]")'
    cache = LimitCache(cache_folder)
    if mode == "auto":
        have, total = cached(suite_units(cases, case_indices, n_seeds, duration, tuple(rows.values()),
                                         **settings), cache)
        if have < total:
            return {}, None, (f"limit rows skipped: {total - have} of {total} solves are not cached in "
                              f"{cache.folder}/; --limit on solves them (each 10-30 s on one core for a "
                              f"10 s road, over --workers processes or on Ray)")
    results, figures = limit_results(cases, case_indices, n_seeds, duration, cache, execution,
                                     env_kwargs=env_kwargs, record=record, rows=rows, **settings)
    return results, figures, (f"limit rows: {figures['solved']} solved, {figures['cache_hits']} from "
                              f"{cache.folder}/ in {figures['wall_time_s']:.1f} s on {execution.location}")
