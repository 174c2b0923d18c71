"""The task description and the batched simulation that both environments are thin shells on.

``SuspensionTask`` validates every argument once and derives what the hot path needs (the
compiled model, substeps per control period, observation indices, reward weights).
``Simulation`` holds the run-time arrays of n cars and advances them with the one dynamics core;
the single env is ``Simulation(task, 1)``, the vector env ``Simulation(task, N)``.
No gymnasium import here: the physics and the task are testable without it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .damper import Damper, PolynomialMRDamper
from .dynamics import (COST_NAMES, N_COSTS, N_SIGNALS, SIGNAL_INDEX, SIGNAL_NAMES,
                       QuarterCarModel, physics_substeps)
from .kernel import N_TOTALS, N_WK_SECTIONS, Cars, Plant, Streams, advance, compiled_block
from .metrics import wk_bilinear_sos
from .road_filter import N_FILTER_COEFFS
from .params import QuarterCarParams, check_nonnegative, check_positive
from .roads import ISO8608, Road, RoadRealisation, make_road, stream_draws
from .stability import check_sim_dt

__all__ = [
    "DEFAULT_OBSERVATION",
    "DEFAULT_REWARD_WEIGHTS",
    "OBSERVABLE_SIGNALS",
    "SuspensionTask",
    "make_task",
    "TaskDescription",
    "Simulation",
]

#: Signals an observation may contain (any subset, any order), all SI: see dynamics.SIGNAL_NAMES.
OBSERVABLE_SIGNALS: tuple[str, ...] = SIGNAL_NAMES

#: The default observation: what a semi-active controller can measure on a car.
DEFAULT_OBSERVATION: tuple[str, ...] = (
    "deflection", "deflection_rate", "body_vel", "body_acc", "wheel_vel", "current")

#: Default weights of the cost terms (reward = -sum of weight * term). Chosen so that comfort
#: dominates and the other terms are of order 0.1-1 of it on an ISO class C road at 20 m/s.
DEFAULT_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"comfort": 1.0, "road_holding": 10.0, "working_space": 1.0, "effort": 0.1})


class FrozenMapping(dict):
    """A read-only dict (picklable, unlike ``types.MappingProxyType``)."""

    def _read_only(self, *args: object, **kwargs: object) -> None:
        raise TypeError("this mapping is read-only")

    __setitem__ = __delitem__ = __ior__ = clear = pop = popitem = setdefault = update = _read_only  # type: ignore[assignment]

    def __reduce__(self) -> tuple[type, tuple[dict]]:
        return FrozenMapping, (dict(self),)

    def __hash__(self) -> int:  # type: ignore[override]
        return hash(tuple(sorted(self.items())))


def _default_road() -> Road:
    return ISO8608("C", speed=20.0)


@dataclass(frozen=True)
class SuspensionTask:
    """Everything that defines an episode, validated; derived values for the hot path.

    Attributes
    ----------
    params : QuarterCarParams
        Plant parameters (Table 1 by default).
    damper : Damper
        Damper model (the paper's polynomial MR damper by default).
    road : Road or str, or a sequence of them
        Road profile, or one per car for a batch (see ``roads.make_road`` for strings).
    sim_dt : float
        Physics (RK4) step [s].
    control_dt : float
        Control period [s], a whole multiple of ``sim_dt``; the action is held over it.
    duration : float
        Episode length [s], a whole multiple of ``control_dt``.
    observation : sequence of str
        Names of the observed signals (``OBSERVABLE_SIGNALS``).
    reward_weights : mapping
        Weights of the cost terms ``COST_NAMES``; missing names take the defaults.
    """

    params: QuarterCarParams = field(default_factory=QuarterCarParams)
    damper: Damper = field(default_factory=PolynomialMRDamper)
    road: Road | str | Sequence[Road | str] = field(default_factory=_default_road)
    sim_dt: float = 0.001
    control_dt: float = 0.005
    duration: float = 10.0
    observation: Sequence[str] = DEFAULT_OBSERVATION
    reward_weights: Mapping[str, float] | None = None

    model: QuarterCarModel = field(init=False, repr=False, compare=False)
    n_sub: int = field(init=False, repr=False, compare=False)
    n_steps: int = field(init=False, repr=False, compare=False)
    observation_index: NDArray[np.intp] = field(init=False, repr=False, compare=False)
    weights: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "model", QuarterCarModel(self.params, self.damper))  # type-checks both
        sim_dt = check_positive("sim_dt", self.sim_dt)
        control_dt = check_positive("control_dt", self.control_dt)
        duration = check_positive("duration", self.duration)
        set_(self, "sim_dt", sim_dt)
        set_(self, "control_dt", control_dt)
        set_(self, "duration", duration)
        set_(self, "n_sub", physics_substeps(control_dt, sim_dt))
        steps = duration / control_dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
            raise ValueError(f"duration ({duration!r} s) must be a whole multiple of control_dt "
                             f"({control_dt!r} s); their ratio is {steps!r}")
        set_(self, "n_steps", int(round(steps)))
        check_sim_dt(self.model, sim_dt)  # RK4's stability region (the current lag's too)
        if isinstance(self.road, (Road, str)):
            set_(self, "road", make_road(self.road))
        elif isinstance(self.road, Sequence):
            set_(self, "road", tuple(make_road(r) for r in self.road))
        else:
            raise TypeError(f"road must be a Road, a road name or a sequence of them, got {self.road!r}")
        set_(self, "observation", self._check_observation(self.observation))
        index = np.array([SIGNAL_INDEX[s] for s in self.observation], dtype=np.intp)
        index.setflags(write=False)
        set_(self, "observation_index", index)
        set_(self, "reward_weights", self._check_weights(self.reward_weights))
        weights = np.array([self.reward_weights[k] for k in COST_NAMES])
        weights.setflags(write=False)
        set_(self, "weights", weights)

    @staticmethod
    def _check_observation(observation: Sequence[str]) -> tuple[str, ...]:
        if isinstance(observation, str) or not isinstance(observation, Sequence):
            raise TypeError(f"observation must be a sequence of signal names, got {observation!r}")
        names = tuple(observation)
        if not names:
            raise ValueError("observation must name at least one signal")
        unknown = [s for s in names if s not in SIGNAL_INDEX]
        if unknown:
            raise ValueError(f"unknown observation signal(s) {unknown}; choose from {list(OBSERVABLE_SIGNALS)}")
        if len(set(names)) != len(names):
            raise ValueError(f"observation names a signal twice: {list(names)}")
        return names

    @staticmethod
    def _check_weights(weights: Mapping[str, float] | None) -> Mapping[str, float]:
        merged = dict(DEFAULT_REWARD_WEIGHTS)
        if weights is not None:
            if not isinstance(weights, Mapping):
                raise TypeError(f"reward_weights must be a mapping of term -> weight, got {weights!r}")
            unknown = sorted(set(weights) - set(COST_NAMES))
            if unknown:
                raise ValueError(f"unknown reward term(s) {unknown}; the terms are {list(COST_NAMES)}")
            for name, value in weights.items():
                merged[name] = check_nonnegative(f"reward_weights[{name!r}]", value)
        return FrozenMapping(merged)

    @property
    def n_samples(self) -> int:
        """Road samples per episode on the half-step grid t = j sim_dt / 2."""
        return 2 * self.n_sub * self.n_steps + 1

    @property
    def max_current(self) -> float:
        """Upper bound of the action [A]."""
        return self.damper.max_current

    @property
    def switch_threshold(self) -> float:
        """Current [A] whose crossings the episode metrics count as switches (half of I_max)."""
        return 0.5 * self.damper.max_current

    def plant(self, max_periods: int | None = None) -> Plant:
        """The kernel's constants for this task, truncating after ``max_periods`` (default
        n_steps). The Wk filter runs at sim_dt; below a 200 Hz physics rate its 100 Hz band
        limit lies beyond Nyquist and is left out."""
        p = self.params
        band_limit = self.sim_dt < 1.0 / 200.0
        return Plant(
            physics=self.model.physics, damper_table=self.model.table,
            static_load=p.static_load, stroke=p.stroke,
            max_current=self.max_current, switch_threshold=self.switch_threshold,
            weights=self.weights, wk_sections=wk_bilinear_sos(self.sim_dt, band_limit=band_limit),
            sim_dt=self.sim_dt, substeps=self.n_sub,
            max_periods=self.n_steps if max_periods is None else int(max_periods))

    def road_for(self, car: int) -> Road:
        """The road profile of car ``car`` (the same for all unless a sequence was given)."""
        return self.road[car] if isinstance(self.road, tuple) else self.road  # type: ignore[return-value]

    def check_road_count(self, n: int) -> None:
        """Raise unless a per-car road sequence has exactly n entries."""
        if isinstance(self.road, tuple) and len(self.road) != n:
            raise ValueError(f"road has {len(self.road)} entries but there are {n} cars")


def make_task(*, params: QuarterCarParams | None = None, damper: Damper | None = None,
              road: Road | str | Sequence[Road | str] | None = None, **settings: Any) -> SuspensionTask:
    """A SuspensionTask from env arguments, None meaning the default (Table 1, the paper's
    damper, ISO 8608 class C at 20 m/s); ``settings`` are SuspensionTask's other fields."""
    given = {"params": params, "damper": damper, "road": road}
    return SuspensionTask(**{k: v for k, v in given.items() if v is not None}, **settings)


class TaskDescription:
    """The public, read-only description of an env's task, for controllers and tools; a mixin
    of both envs (each sets ``self.task``)."""

    task: SuspensionTask

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Names of the observation entries, in order."""
        return self.task.observation  # type: ignore[return-value]

    @property
    def params(self) -> QuarterCarParams:
        """The plant's parameters (the nominal model for controllers)."""
        return self.task.params

    @property
    def damper(self) -> Damper:
        """The damper model."""
        return self.task.damper

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return self.task.control_dt

    @property
    def sim_dt(self) -> float:
        """Physics (RK4) step [s]."""
        return self.task.sim_dt


class Simulation:
    """Run-time arrays of n cars on one task, advanced one control period at a time.

    ``plant``, ``cars`` and ``streams`` are the kernel's typed bundles (see ``kernel.py``);
    read them, and write only ``cars.command`` (the current [A] held over the next period).
    Resetting a car costs O(1) for streamed roads (ISO 8608 by shaping filter): nothing of
    the episode's length is drawn, stored or scanned, and with only such roads the memory is
    O(n). Other roads are tabulated on the half-step grid, one column per distinct
    deterministic profile (sampled once, shared by its cars) and one per car with a random road
    without a stream (``ISO8608(method="harmonic")``, user roads; refilled at its resets).
    """

    def __init__(self, task: SuspensionTask, n: int, max_periods: int | None = None,
                 parallel: bool = False) -> None:
        if not isinstance(task, SuspensionTask):
            raise TypeError(f"task must be a SuspensionTask, got {type(task).__name__}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"the number of cars must be a positive int, got {n!r}")
        task.check_road_count(int(n))
        self.task = task
        self.n = n = int(n)
        self.max_periods = task.n_steps if max_periods is None else min(task.n_steps, int(max_periods))
        self.parallel = bool(parallel)
        self.plant = task.plant(self.max_periods)
        k = len(task.observation)
        self.cars = Cars(
            state=task.model.initial_state(n), command=np.zeros(n),
            active=np.ones(n, dtype=np.bool_), period=np.zeros(n, dtype=np.int64),
            signals=np.zeros((N_SIGNALS, n)), returns=np.zeros((1 + N_COSTS, n)),
            flags=np.zeros((2, n), dtype=np.bool_), observation=np.zeros((n, k), dtype=np.float32),
            observation_index=task.observation_index)
        self._half_step = 0.5 * task.sim_dt
        self._tabulated: list[Road | None] = [None] * n  # the road in each car's table column
        self._shared: dict[Road, int] = {}  # column of each deterministic road (cars share it)
        self._private: dict[int, int] = {}  # column of a car whose random road is tabulated
        self.streams = Streams(
            road_state=np.zeros((2, n)), road_coefficients=np.zeros((N_FILTER_COEFFS, n)),
            road_key=np.zeros(n, dtype=np.uint64), road_table=np.zeros((1, 2, 1)),
            road_column=np.zeros(n, dtype=np.intp),
            road_window=np.zeros((2 * task.n_sub + 1, 2, n)), scratch=np.zeros((4, n)),
            wk_state=np.zeros((2 * N_WK_SECTIONS, n)), totals=np.zeros((N_TOTALS, n)))
        # streamed roads: each car's filter coefficients and start factor, looked up once
        self._streamed = np.zeros(n, dtype=np.bool_)
        self._coefficients = np.zeros((N_FILTER_COEFFS, n))
        self._start_factors = np.zeros((3, n))
        for car in range(n):
            road = task.road_for(car)
            if _streamed(road):
                self._streamed[car] = True
                self._coefficients[:, car] = road.filter_coefficients(self._half_step)
                self._start_factors[:, car] = road.start_factor
            elif not road.is_random:  # deterministic profiles: sampled once, at construction
                self._tabulate(car, road)
        self._over = np.zeros(n, dtype=np.bool_)  # cars whose episode has ended
        self._n_over = 0
        self._block: Callable[..., int] | None = None  # the compiled kernel for these bundles
        self._all_active = True

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_block"] = None  # a compiled entry point: looked up again after unpickling
        return state

    # ------------------------------------------------------------------ roads

    def _samples(self, realisation: RoadRealisation) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Heights [m] and velocities [m/s] of a realisation on the episode's half-step grid."""
        return realisation.sample(0.0, self._half_step, self.task.n_samples)

    def _tabulate(self, car: int, road: Road | None, rng: np.random.Generator | None = None) -> None:
        """Point car ``car`` at a table column holding ``road`` (None: column 0, zeros).

        A deterministic road is sampled once into a column shared by every car on it; a
        random one gets a new realisation from ``rng`` in the car's own column. The table holds
        the episode's half-step samples per column, (n_samples, 2, columns): memory grows with
        the distinct tabulated roads, not with the cars."""
        if road is None:
            column = 0
        elif road.is_random:
            column = self._private.setdefault(car, self._new_column())
            self._fill(column, road.realise(rng, self.task.duration,
                                            sample_interval=self._half_step))
        elif road in self._shared:
            column = self._shared[road]
        else:
            column = self._shared[road] = self._new_column()
            self._fill(column, road.realise(None, self.task.duration))
        self.streams.road_column[car] = column
        self._tabulated[car] = road

    def _new_column(self) -> int:
        """Append a zero column to the road table (the first also gives it its rows)."""
        table = self.streams.road_table
        rows = self.task.n_samples
        grown = np.zeros((rows, 2, table.shape[2] + 1))
        if table.shape[0] == rows:
            grown[:, :, :-1] = table
        self.streams = self.streams._replace(road_table=grown)
        return table.shape[2]

    def _fill(self, column: int, realisation: RoadRealisation) -> None:
        table = self.streams.road_table
        table[:, 0, column], table[:, 1, column] = self._samples(realisation)

    # ------------------------------------------------------------------ episodes

    def reset_car(self, car: int, rng: np.random.Generator, road: Road | None = None) -> None:
        """Start car ``car`` at rest on a fresh realisation of its road drawn from ``rng``."""
        self.reset_cars(np.array([car]), [rng], road)

    def reset_cars(self, cars: NDArray[np.intp], rngs: Sequence[np.random.Generator],
                   road: Road | None = None) -> None:
        """Start ``cars`` at rest, each on a fresh realisation of its road (``road`` overrides
        the task's for these cars) drawn from its generator in ``rngs`` (one per car, in order)."""
        task, streams = self.task, self.streams
        cars = np.asarray(cars, dtype=np.intp)
        h = self._half_step
        if road is None:
            streamed = self._streamed[cars]
            coefficients, factors = self._coefficients[:, cars], self._start_factors[:, cars]
        else:
            streamed = np.full(cars.size, _streamed(road))
            if _streamed(road):
                coefficients = np.repeat(road.filter_coefficients(h)[:, None], cars.size, axis=1)
                factors = np.repeat(np.array(road.start_factor)[:, None], cars.size, axis=1)
        keys = np.zeros(cars.size, dtype=np.uint64)
        eta = np.zeros((2, cars.size))
        for k, (car, rng) in enumerate(zip(cars.tolist(), rngs, strict=True)):
            if streamed[k]:  # the draws only; the rest is vectorised below
                keys[k], eta[0, k], eta[1, k] = stream_draws(rng)
                if self._tabulated[car] is not None:
                    self._tabulate(car, None)
                continue
            profile = task.road_for(car) if road is None else road
            if profile.is_random or self._tabulated[car] != profile:
                self._tabulate(car, profile, rng)  # (random: a new realisation)
        streams = self.streams  # the table may have grown
        on = cars[streamed]
        streams.road_key[cars] = keys
        streams.road_state[:, cars] = 0.0
        streams.road_coefficients[:, cars] = 0.0
        if on.size:  # the stationary start, (z0, v0) = chol(P_inf) eta, as ISO8608.filter_start
            f, e = factors[:, streamed], eta[:, streamed]
            streams.road_state[0, on] = f[0] * e[0]
            streams.road_state[1, on] = f[1] * e[0] + f[2] * e[1]
            streams.road_coefficients[:, on] = coefficients[:, streamed]
        streams = self.streams
        columns = streams.road_column[cars]
        start_height = streams.road_table[0, 0, columns] + streams.road_state[0, cars]
        start_velocity = streams.road_table[0, 1, columns] + streams.road_state[1, cars]
        c = self.cars
        c.state[:, cars] = task.model.initial_state(cars.size, start_height)
        c.command[cars] = 0.0
        c.period[cars] = 0
        c.returns[:, cars] = 0.0
        c.flags[:, cars] = False
        streams.wk_state[:, cars] = 0.0
        streams.totals[:, cars] = 0.0
        self._over[cars] = False
        self._n_over = int(np.count_nonzero(self._over))
        row = task.model.signals(c.state[:, cars], start_height, start_velocity)
        for k, name in enumerate(SIGNAL_NAMES):
            c.signals[k, cars] = row[name]

    def observation(self) -> NDArray[np.float32]:
        """(n, k) float32 observations of the current signals (a new array)."""
        return self.cars.signals[self.task.observation_index].T.astype(np.float32)

    def advance(self, active: NDArray[np.bool_] | None = None) -> tuple[NDArray[np.float32], int]:
        """One control period for every car (or those with ``active`` True), each at its own
        period, in one kernel call, with ``cars.command`` held (set it first). Returns the new
        (n, k) float32 observations (a new array; zeros for inactive cars) and how many cars'
        episodes ended (see ``cars.flags``). Raises if an active car's episode is already over."""
        c = self.cars
        if active is None:
            if not self._all_active:
                c.active[:] = True
                self._all_active = True
        else:
            c.active[:] = active
            self._all_active = False
        if self._n_over and (self._over & c.active).any():
            raise RuntimeError("a car's episode is over: reset it before advancing")
        if self._block is None:
            self._block = compiled_block(self.plant, c, self.streams)
        ended = advance(self.plant, c, self.streams, self.parallel, self._block)
        if ended:
            self._over |= c.flags[0] | c.flags[1]
            self._n_over = int(np.count_nonzero(self._over))
        return c.observation.copy(), ended

    @property
    def time(self) -> NDArray[np.float64]:
        """Simulated time of each car in its episode [s]."""
        return self.cars.period * self.task.control_dt

    # Views of the cars' arrays under their physical names (write only ``command``).
    state = property(lambda self: self.cars.state, doc="(5, n) dynamics.STATE_NAMES")
    command = property(lambda self: self.cars.command, doc="(n,) current held next period [A]")
    signals = property(lambda self: self.cars.signals, doc="(N_SIGNALS, n) dynamics.SIGNAL_NAMES")
    returns = property(lambda self: self.cars.returns, doc="(1 + N_COSTS, n) reward and terms")
    flags = property(lambda self: self.cars.flags, doc="(2, n) terminated, truncated")
    step_index = property(lambda self: self.cars.period, doc="(n,) periods done per car")


def _streamed(road: Road) -> bool:
    """True for roads the kernel generates on the fly (ISO 8608 by shaping filter)."""
    return isinstance(road, ISO8608) and road.method == "filter"


@njit(cache=True)
def _clip_into(actions: NDArray[np.floating], max_current: float, count_limit: float,
               out: NDArray[np.float64], clipped: NDArray[np.bool_]) -> int:
    """out = actions[:, 0] clipped to [0, max_current], marking those below 0 or above
    count_limit as clipped; returns the count of non-finite actions (then out is incomplete)."""
    bad = 0
    for i in range(out.size):
        value = float(actions[i, 0])
        if not math.isfinite(value):
            bad += 1
        low = value < 0.0
        high = value > max_current
        clipped[i] = low or value > count_limit
        out[i] = 0.0 if low else (max_current if high else value)
    return bad


def check_commands(action: object, max_current: float, out: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Validate a batch of actions of shape (n, 1) with n = out.size and write the commands
    [A], clipped to [0, max_current], into ``out``; returns the mask of clipped actions.
    NaN/inf, a non-numeric dtype or a wrong shape raise ValueError (``out`` is then unchanged)."""
    n = out.size
    if not (isinstance(action, np.ndarray) and action.dtype.kind == "f"):
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"actions must be numeric, got {action!r}") from error
    if action.shape != (n, 1):
        raise ValueError(f"actions must have shape {(n, 1)}, got {action.shape}")
    commands = np.empty(n)
    clipped = np.empty(n, dtype=np.bool_)
    if _clip_into(action, float(max_current), _count_limit(float(max_current)), commands, clipped):
        rows = np.flatnonzero(~np.isfinite(action[:, 0]))
        raise ValueError(f"actions must be finite (currents in A); sub-env(s) {rows[:10].tolist()} "
                         f"got {action[rows[:10], 0].tolist()}")
    out[:] = commands
    return clipped


def check_command(action: object, max_current: float) -> tuple[float, bool]:
    """Single-car fast path of ``check_commands``: (command [A] clipped, whether it was clipped)."""
    if isinstance(action, np.ndarray) and action.shape == (1,) and action.dtype.kind in "fiu":
        value = float(action[0])
    else:
        try:
            array = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"action must be numeric, got {action!r}") from error
        if array.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {array.shape}")
        value = float(array[0])
    if not math.isfinite(value):
        raise ValueError(f"action must be finite (a current in A), got {value!r}")
    if value < 0.0:
        return 0.0, True
    if value > max_current:  # the action space's float32 high is not counted as clipped
        return max_current, value > _count_limit(max_current)
    return value, False


def _count_limit(max_current: float) -> float:
    """Commands above this count as clipped: max_current, or its float32 image if that is larger
    (an action at the action space's float32 ``high`` is in range)."""
    return max(max_current, float(np.float32(max_current)))
