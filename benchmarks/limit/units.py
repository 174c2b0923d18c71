"""One solve of the offline optimal bound as an independent, content-keyed, cached unit.

A :class:`LimitUnit` is a road realisation, an objective and the episode's settings; its
:meth:`~LimitUnit.key` is a digest of everything the solution depends on (the road and its
samples, the seed, the plant, the damper, the objective, the duration, the time steps, the
horizon handling, the warm start, the solver settings, the problem's version ``FORMULATION`` and
the CasADi version). :func:`solve_unit` solves it (``mr_suspension_env.optimal.optimal_currents``,
warm-started from the tuned skyhook law's currents on the same realisation); a
:class:`LimitCache` keeps the solutions (default ``runs/limit-cache/``, untracked), so a rerun
only reads them.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers import SkyhookController
from controllers.rollout import policy_currents
from controllers.skyhook import DEFAULT_SKYHOOK_C_SKY
from mr_suspension_env import optimal
from mr_suspension_env.damper import Damper, PolynomialMRDamper
from mr_suspension_env.optimal import DEFAULT_SOLVER_OPTIONS, OBJECTIVES, optimal_currents, road_samples_for
from mr_suspension_env.params import QuarterCarParams
from mr_suspension_env.roads import Road
from mr_suspension_env.simulation import SuspensionTask

from benchmarks.execution.store import UnitStore
from benchmarks.reporting import RUNS

__all__ = ["LIMIT_ROWS", "LimitUnit", "LimitSolution", "LimitCache", "DEFAULT_CACHE", "FORMULATION",
           "solve_unit", "solved_arrays", "as_arrays", "from_arrays", "replay_tolerance"]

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
        return None if data is None else from_arrays(data)


def as_arrays(solution: LimitSolution) -> dict[str, NDArray[Any]]:
    return {"currents": solution.currents, "meta": np.array(json.dumps(solution.meta()))}


def from_arrays(data: Mapping[str, NDArray[Any]]) -> LimitSolution:
    return LimitSolution(currents=np.array(data["currents"], dtype=np.float64), **json.loads(str(data["meta"])))


def solved_arrays(unit: LimitUnit) -> dict[str, NDArray[Any]]:
    """``solve_unit(unit)`` as the arrays the cache stores (the unit of ``run_units``)."""
    return as_arrays(solve_unit(unit))
