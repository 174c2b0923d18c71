"""The offline optimal bound as a benchmark row: solved per road realisation, cached, replayed.

For every road realisation a benchmark drives (the same evaluation seeds as the policies) and
every objective, ``mr_suspension_env.optimal.optimal_currents`` finds the current sequence
that minimises that episode metric, warm-started from the tuned skyhook law's currents on the
same realisation. One solve per objective: the a_w-optimal sequence is not the z_s''-optimal
one, so the ``limit-wk`` row (objective body_acc_wk_rms) bounds a_w and the ``limit-rms`` row
(objective body_acc_rms) bounds RMS z_s''. Deterministic roads are solved once (every seed
drives the same road). The sequences are then played open loop (``OpenLoopPolicy``) through
the same native vector env as the policies, so the limit is scored exactly as they are; the
replay must reproduce the optimiser's objective to 1e-6 relative.

Horizon: each episode is one NLP over its whole length (``window`` None): at the benchmark's
10 s that is one solve of 12-30 s on one core, and windows would only add the overlap's work
and a heuristic's loss. ``LimitUnit.window``/``overlap`` solve longer episodes in windows.
The bound is unconstrained (no DLC or stroke limit): the pure comfort limit of the damper.

Solutions are cached on disk (default ``runs/limit-cache/``, untracked), one file per content
key: the road and its samples, the seed, the plant, the damper, the objective, the duration,
the time steps, the horizon handling, the warm start, the solver settings, the problem's
version (``FORMULATION``) and the CasADi version. A rerun only reads the cache. The solves of a run are
independent units, mapped over worker processes by ``map_units``.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.damper import Damper, PolynomialMRDamper
from mr_suspension_env.evaluation import EvaluationResult, RoadCase, evaluate_policy_on_suite, evaluation_seed
from mr_suspension_env.params import QuarterCarParams
from mr_suspension_env.roads import Road
from mr_suspension_env.simulation import SuspensionTask

from benchmarks.execution import UnitStore, available_cpus, run_units
from benchmarks.reporting import RUNS

__all__ = ["LIMIT_ROWS", "LimitUnit", "LimitSolution", "LimitCache", "DEFAULT_CACHE", "map_units",
           "solve_unit", "solve_limits", "suite_units", "limit_results", "gap_shares",
           "add_limit_arguments", "limit_workers", "default_workers", "replay_tolerance", "cached", "benchmark_limit"]

#: Benchmark row name -> the objective its currents minimise (an env episode metric).
LIMIT_ROWS: Mapping[str, str] = {"limit-wk": "body_acc_wk_rms", "limit-rms": "body_acc_rms"}
#: Default cache folder, relative to the working directory (untracked, under runs/).
DEFAULT_CACHE = RUNS / "limit-cache"
#: The env's replay of a cached sequence must give the optimiser's objective to this (relative).
replay_tolerance = 1e-6
#: The version of the problem ``optimal_currents`` solves, in every cache key: change it when the
#: transcription, the objective or the solver's defaults change (edits that leave the problem as
#: it is, e.g. renames, keep the cache). A change of the env's physics shows as a failed replay.
FORMULATION = "optimal_currents 1: multiple shooting of the env's RK4 model, IPOPT, skyhook warm start"


@dataclass(frozen=True)
class LimitUnit:
    """One independent solve: a road realisation, an objective and the settings of the episode.

    ``seed`` is the env's reset seed of a random road (None for a deterministic road, whose
    realisation does not depend on it). ``window``/``overlap`` [s] choose the horizon handling
    (None: the whole episode in one NLP). ``solver_options`` override
    ``optimal.DEFAULT_SOLVER_OPTIONS`` as (name, value) pairs.
    """

    road: Road
    seed: int | None
    objective: str
    duration: float
    sim_dt: float = 0.001
    control_dt: float = 0.005
    params: QuarterCarParams = field(default_factory=QuarterCarParams)
    damper: Damper = field(default_factory=PolynomialMRDamper)
    window: float | None = None
    overlap: float | None = None
    solver_options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        from mr_suspension_env.optimal import OBJECTIVES

        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {list(OBJECTIVES)}, got {self.objective!r}")
        if self.road.is_random and self.seed is None:
            raise ValueError(f"a random road ({self.road!r}) needs the seed the env resets with")
        if not self.road.is_random:
            object.__setattr__(self, "seed", None)   # one realisation whatever the seed

    def task(self) -> SuspensionTask:
        """The env task of this unit (the plant, damper, road, time steps and duration)."""
        return SuspensionTask(params=self.params, damper=self.damper, road=self.road, sim_dt=self.sim_dt,
                              control_dt=self.control_dt, duration=self.duration)

    def key(self) -> str:
        """The content key of the solve: a digest of everything its result depends on."""
        from mr_suspension_env import optimal
        from mr_suspension_env.optimal import DEFAULT_SOLVER_OPTIONS, road_samples_for

        from controllers.skyhook import DEFAULT_SKYHOOK_C_SKY

        ca = optimal._casadi()
        task = self.task()
        samples = road_samples_for(task, self.road, self.seed)
        options = {**DEFAULT_SOLVER_OPTIONS, **dict(self.solver_options)}
        ingredients = {
            "road": repr(self.road), "seed": self.seed,
            "road_samples": hashlib.sha256(np.ascontiguousarray(samples).tobytes()).hexdigest(),
            "params": repr(self.params), "damper": repr(self.damper),
            "damper_table": hashlib.sha256(np.ascontiguousarray(self.damper.table).tobytes()).hexdigest(),
            "objective": self.objective, "duration": repr(float(self.duration)),
            "sim_dt": repr(float(self.sim_dt)), "control_dt": repr(float(self.control_dt)),
            "window": repr(self.window), "overlap": repr(self.overlap),
            "warm_start": f"skyhook c_sky={DEFAULT_SKYHOOK_C_SKY!r}",
            "solver_options": sorted((name, repr(value)) for name, value in options.items()),
            "formulation": FORMULATION,
            "casadi": ca.__version__,
        }
        return hashlib.sha256(json.dumps(ingredients, sort_keys=True).encode()).hexdigest()[:32]


@dataclass(frozen=True)
class LimitSolution:
    """The solved sequence of one unit and how it was found (``optimal.OptimalResult``'s figures).

    ``value``, ``passive_value`` and ``warm_start_value`` are the objective (the metric squared,
    [m^2/s^4]) of the sequence, of passive 0 A and of the skyhook warm start; ``wall_time`` [s]
    is the solve's, building the problem and the warm start included.
    """

    currents: NDArray[np.float64]
    objective: str
    value: float
    passive_value: float
    warm_start_value: float
    status: str
    success: bool
    iterations: int
    constraint_violation: float
    wall_time: float
    windows: int

    def meta(self) -> dict[str, Any]:
        """Every field but the currents, JSON-ready."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__ if name != "currents"}


def solve_unit(unit: LimitUnit) -> LimitSolution:
    """Solve one unit: the skyhook law's currents on the realisation as the warm start, then
    ``optimal_currents`` over the episode (in windows if the unit says so)."""
    from controllers import SkyhookController
    from mr_suspension_env.optimal import optimal_currents, policy_currents, road_samples_for

    started = time.perf_counter()
    task = unit.task()
    samples = road_samples_for(task, unit.road, unit.seed)
    warm, _ = policy_currents(task, unit.road, unit.seed, SkyhookController)
    result = optimal_currents(task, samples, unit.objective, warm_start=warm, window=unit.window,
                              overlap=unit.overlap, solver_options=dict(unit.solver_options))
    return LimitSolution(result.currents, unit.objective, result.value, result.passive_value,
                         result.warm_start_value, result.status, result.success, result.iterations,
                         result.constraint_violation, time.perf_counter() - started, result.windows)


class LimitCache(UnitStore):
    """Solutions on disk, one ``<key>.npz`` per content key (``LimitUnit.key``): the currents
    and the other figures as JSON (``execution.UnitStore``)."""

    def __init__(self, folder: Path | str = DEFAULT_CACHE) -> None:
        super().__init__(folder)

    def get(self, key: str) -> LimitSolution | None:
        """The cached solution of ``key``, or None."""
        data = self.load(key)
        return None if data is None else _from_arrays(data)


def _as_arrays(solution: LimitSolution) -> dict[str, NDArray[Any]]:
    return {"currents": solution.currents, "meta": np.array(json.dumps(solution.meta()))}


def _from_arrays(data: Mapping[str, NDArray[Any]]) -> LimitSolution:
    return LimitSolution(currents=np.array(data["currents"], dtype=np.float64), **json.loads(str(data["meta"])))


def _solved(solve: Callable[[LimitUnit], LimitSolution], unit: LimitUnit) -> dict[str, NDArray[Any]]:
    """``solve(unit)`` as the arrays the cache stores."""
    return _as_arrays(solve(unit))


def default_workers() -> int:
    """The CPUs this process may use."""
    return available_cpus()


def map_units(fn: Callable[[Any], Any], units: Sequence[Any], workers: int, store: UnitStore | None = None,
              keys: Sequence[str] | None = None, execution: Mapping[str, Any] | None = None) -> list[Any]:
    """``[fn(u) for u in units]``, in order: the one place where the limit's solves are
    dispatched, through ``execution.run_units`` (in this process for one worker, else over
    ``workers`` spawned processes with one BLAS thread each). With ``store`` and ``keys``,
    stored units are loaded and each finished one is stored as it arrives, so an interrupted
    run keeps what it solved. ``execution`` with ``backend="ray"`` (``run_units``' keywords,
    e.g. from ``execution_options``) runs them as Ray tasks instead."""
    if execution is not None and execution.get("backend") == "ray":
        return run_units(fn, units, store=store, keys=keys, **execution)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    backend = "serial" if workers == 1 or len(units) <= 1 else "processes"
    return run_units(fn, units, backend=backend, num_cpus=workers, store=store, keys=keys)


def solve_limits(units: Sequence[LimitUnit], cache: LimitCache, workers: int = 1,
                 solve: Callable[[LimitUnit], LimitSolution] = solve_unit,
                 execution: Mapping[str, Any] | None = None) -> tuple[list[LimitSolution], dict[str, Any]]:
    """The solution of every unit (in order), read from ``cache`` or solved (each distinct key
    once, over ``workers``) and stored; and the run's figures (hits, solves, wall time)."""
    started = time.perf_counter()
    keys = [unit.key() for unit in units]
    first = {key: unit for key, unit in zip(reversed(keys), reversed(units))}
    # the Wk problems are the longest: start them first so that the workers finish together
    distinct = sorted(dict.fromkeys(keys), key=lambda key: first[key].objective != "body_acc_wk_rms")
    hits = sum(cache.path(key).is_file() for key in distinct)
    arrays = map_units(functools.partial(_solved, solve), [first[key] for key in distinct], workers,
                       store=cache, keys=distinct, execution=execution)
    found = {key: _from_arrays(data) for key, data in zip(distinct, arrays)}
    solved = list(found.values())
    figures = {"units": len(units), "distinct": len(distinct), "cache_hits": hits,
               "solved": len(distinct) - hits, "workers": workers, "wall_time_s": time.perf_counter() - started,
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
                  cache: LimitCache, workers: int = 1, env_kwargs: Mapping[str, Any] | None = None,
                  record: Sequence[str] = (), rows: Mapping[str, str] = LIMIT_ROWS,
                  execution: Mapping[str, Any] | None = None,
                  **settings: Any) -> tuple[dict[str, EvaluationResult], dict[str, Any]]:
    """The limit rows (``rows``: name -> objective) of a run, as the policies' results: each
    row's sequences replayed through one native vector env on the same realisations. Checks
    that the replay reproduces each solve's objective to ``replay_tolerance``; returns the
    results by row name and the solve figures."""
    from controllers import OpenLoopPolicy

    env_kwargs = {**dict(env_kwargs or {}), "duration": duration}
    for name in ("sim_dt", "control_dt", "params", "damper"):
        if name in settings:
            env_kwargs[name] = settings[name]
    units = suite_units(cases, case_indices, n_seeds, duration, tuple(rows.values()), **settings)
    solutions, figures = solve_limits(units, cache, workers, execution=execution)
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


def gap_shares(passive: NDArray[np.float64], policy: NDArray[np.float64],
               limit: NDArray[np.float64]) -> NDArray[np.float64]:
    """The share of the passive-to-limit improvement a policy achieves, per realisation:
    (J_passive - J_policy) / (J_passive - J_limit), elementwise on paired arrays (same road,
    same seed). 0 is passive, 1 the limit, < 0 worse than passive; NaN where the limit is not
    better than passive (no gap to share)."""
    passive, policy, limit = (np.asarray(a, dtype=np.float64) for a in (passive, policy, limit))
    gap = passive - limit
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(gap > 0.0, (passive - policy) / gap, math.nan)


def add_limit_arguments(parser: argparse.ArgumentParser, default: str = "auto") -> None:
    """``--limit {auto,on,off}``, ``--limit-cache`` and ``--workers`` on a benchmark's parser."""
    parser.add_argument("--limit", choices=("auto", "on", "off"), default=default,
                        help="the offline optimal bound rows: on (solve what the cache lacks), off, or "
                             "auto (only if every solve is cached) (default %(default)s)")
    parser.add_argument("--limit-cache", type=Path, default=DEFAULT_CACHE,
                        help=f"folder of the cached solves (default {DEFAULT_CACHE.as_posix()}/, untracked)")
    parser.add_argument("--workers", type=int, default=None,
                        help=f"processes for the solves (default: the CPUs available, {default_workers()})")


def limit_workers(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """The processes of the limit's solves: ``--workers``, else the CPUs available; >= 1."""
    if args.workers is None:
        return default_workers()
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    return int(args.workers)


def cached(units: Sequence[LimitUnit], cache: LimitCache) -> tuple[int, int]:
    """(distinct solves cached, distinct solves) of ``units``."""
    keys = set(unit.key() for unit in units)
    return sum(cache.path(key).is_file() for key in keys), len(keys)


def benchmark_limit(mode: str, cases: Sequence[RoadCase], case_indices: Sequence[int], n_seeds: int,
                    duration: float, cache_folder: Path | str = DEFAULT_CACHE, workers: int = 1,
                    env_kwargs: Mapping[str, Any] | None = None, record: Sequence[str] = (),
                    rows: Mapping[str, str] = LIMIT_ROWS, execution: Mapping[str, Any] | None = None,
                    **settings: Any) -> tuple[dict[str, EvaluationResult], dict[str, Any] | None, str]:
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
                              f"10 s road, over --workers processes)")
    results, figures = limit_results(cases, case_indices, n_seeds, duration, cache, workers,
                                     env_kwargs=env_kwargs, record=record, rows=rows, execution=execution,
                                     **settings)
    return results, figures, (f"limit rows: {figures['solved']} solved, {figures['cache_hits']} from "
                              f"{cache.folder}/ in {figures['wall_time_s']:.1f} s on {workers} workers")
