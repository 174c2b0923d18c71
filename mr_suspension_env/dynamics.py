"""The one batched dynamics core: eqs. (1)-(2), fixed-step RK4, over a batch of n cars.

State of each car (SI units, from static equilibrium): the rows of an array of shape (5, n)
(structure of arrays: the batch is the last, contiguous axis, so the kernels vectorise over it):

    body_pos   z_s  [m]      body_vel   z_s' [m/s]
    wheel_pos  z_u  [m]      wheel_vel  z_u' [m/s]
    current    I    [A]      the current applied in the damper coil

With no current lag the applied current equals the command held over the control period; with a
lag (damper ``time_constant`` > 0) it follows dI/dt = (I_command - I) / time_constant.

The road enters as samples on the half-step grid t = j * sim_dt / 2 (precomputed at reset), so
that RK4's midpoint evaluations read the exact road; ``advance`` does no road work itself.
The compiled kernels are the only implementation of the equations of motion: the single env,
the vector env, the benchmarks and the reference tests all call them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import llvmlite.binding as llvm
import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from .damper import TABLE_SIZE, Damper, PolynomialMRDamper, damper_force
from .params import QuarterCarParams, check_positive

__all__ = [
    "STATE_NAMES",
    "SIGNAL_NAMES",
    "COST_NAMES",
    "QuarterCarModel",
    "advance_cars",
    "advance_batch",
    "physics_substeps",
]

# The batch loop of ``advance_cars`` touches a dozen array rows; LLVM's default budget of
# run-time alias checks (128) is too small for it and leaves the loop scalar, about 4x slower.
# Raising the budget changes no result: it only lets the vectoriser emit its overlap checks.
llvm.set_option("", "-vectorize-memory-check-threshold=1024")

STATE_NAMES: tuple[str, ...] = ("body_pos", "body_vel", "wheel_pos", "wheel_vel", "current")
BODY_POS, BODY_VEL, WHEEL_POS, WHEEL_VEL, CURRENT = range(5)

#: Signals the kernel reports at the end of each control period, in this column order [SI].
SIGNAL_NAMES: tuple[str, ...] = (
    "body_pos",         # z_s [m]
    "body_vel",         # z_s' [m/s]
    "wheel_pos",        # z_u [m]
    "wheel_vel",        # z_u' [m/s]
    "current",          # applied current I [A]
    "deflection",       # z_s - z_u [m]
    "deflection_rate",  # z_s' - z_u' [m/s]
    "body_acc",         # z_s'' [m/s^2]
    "wheel_acc",        # z_u'' [m/s^2]
    "tire_force",       # dynamic tire load: contact force minus static load [N], + = more compression
    "road_height",      # z_r [m]
    "road_velocity",    # z_r' [m/s]
    "damper_force",     # F(v, I) [N]
    "tire_deflection",  # z_u - z_r [m] (the paper's x3)
)
SIGNAL_INDEX: dict[str, int] = {name: i for i, name in enumerate(SIGNAL_NAMES)}
N_SIGNALS = len(SIGNAL_NAMES)

#: Per-step cost terms, averaged over the physics steps of a control period (dimensionless
#: except comfort): comfort (z_s'')^2 [m^2/s^4], road holding (tire_force / static load)^2,
#: working space (deflection / stroke)^2, effort (current / max_current)^2.
COST_NAMES: tuple[str, ...] = ("comfort", "road_holding", "working_space", "effort")
N_COSTS = len(COST_NAMES)

#: Signals the kernel records every control period for the episode metrics.
RECORDED_SIGNALS: tuple[str, ...] = ("body_acc", "deflection", "tire_force", "current")
RECORDED_INDEX: tuple[int, ...] = tuple(SIGNAL_INDEX[name] for name in RECORDED_SIGNALS)
N_RECORDED = len(RECORDED_SIGNALS)

# Layout of the packed plant vector passed to the kernels.
(P_MS, P_MU, P_KS, P_KT, P_CT, P_STROKE, P_KSTOP, P_BUMP, P_LIFT,
 P_STATIC, P_TAU, P_IMAX, P_INV_MS, P_INV_MU, P_INV_TAU, P_STOP_AT, P_TIRE_FLOOR) = range(17)
N_PLANT = 17


@njit(cache=True, inline="always")
def _forces(zs: float, vs: float, zu: float, vu: float, current: float, zr: float, vr: float,
            plant: NDArray[np.float64], table: NDArray[np.float64]) -> tuple[float, float, float]:
    """(suspension force on the body, downward [N]; damper force [N]; dynamic tire force [N])."""
    deflection = zs - zu
    f_damper = damper_force(vs - vu, current, table)                     # f_mr of eq. (3)
    # k_s (z_s - z_u), plus the bump stops beyond the stroke (P_STOP_AT = inf when disabled;
    # written without branches so the batch loop vectorises)
    excess = abs(deflection) - plant[P_STOP_AT]
    excess = excess if excess > 0.0 else 0.0
    f_spring = plant[P_KS] * deflection + math.copysign(plant[P_KSTOP] * excess, deflection)
    # -k_t (z_u - z_r) of eq. (2); with lift-off the contact force cannot pull (P_TIRE_FLOOR is
    # minus the static load, else -inf)
    f_tire = plant[P_KT] * (zr - zu) + plant[P_CT] * (vr - vu)
    f_tire = f_tire if f_tire > plant[P_TIRE_FLOOR] else plant[P_TIRE_FLOOR]
    return f_spring + f_damper, f_damper, f_tire


@njit(cache=True, inline="always")
def _derivatives(zs: float, vs: float, zu: float, vu: float, current: float, command: float,
                 zr: float, vr: float, plant: NDArray[np.float64], table: NDArray[np.float64]
                 ) -> tuple[float, float, float, float, float]:
    """Time derivatives of (z_s, z_s', z_u, z_u', I)."""
    f_susp, _, f_tire = _forces(zs, vs, zu, vu, current, zr, vr, plant, table)
    body_acc = -f_susp * plant[P_INV_MS]                               # eq. (1)
    wheel_acc = (f_susp + f_tire) * plant[P_INV_MU]                    # eq. (2)
    current_rate = (command - current) * plant[P_INV_TAU]              # coil lag (0 if none)
    return vs, body_acc, vu, wheel_acc, current_rate


@njit(cache=True, inline="always")
def _rk4_step(zs: float, vs: float, zu: float, vu: float, current: float, command: float,
              zr0: float, vr0: float, zr1: float, vr1: float, zr2: float, vr2: float, dt: float,
              plant: NDArray[np.float64], table: NDArray[np.float64]
              ) -> tuple[float, float, float, float, float]:
    """One classical RK4 step of length dt; road at t, t + dt/2, t + dt. Returns the new state."""
    h2 = 0.5 * dt
    a = _derivatives(zs, vs, zu, vu, current, command, zr0, vr0, plant, table)
    b = _derivatives(zs + h2 * a[0], vs + h2 * a[1], zu + h2 * a[2], vu + h2 * a[3],
                     current + h2 * a[4], command, zr1, vr1, plant, table)
    c = _derivatives(zs + h2 * b[0], vs + h2 * b[1], zu + h2 * b[2], vu + h2 * b[3],
                     current + h2 * b[4], command, zr1, vr1, plant, table)
    d = _derivatives(zs + dt * c[0], vs + dt * c[1], zu + dt * c[2], vu + dt * c[3],
                     current + dt * c[4], command, zr2, vr2, plant, table)
    w = dt / 6.0
    return (zs + w * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]),
            vs + w * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1]),
            zu + w * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2]),
            vu + w * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3]),
            current + w * (a[4] + 2.0 * b[4] + 2.0 * c[4] + d[4]))


@njit(cache=True, inline="always")
def _store_state_signals(out: NDArray[np.float64], i: int, on: bool, zs: float, vs: float,
                         zu: float, vu: float, current: float) -> None:
    """Write rows 0-6 of SIGNAL_NAMES (the state and the deflection) into column i of out if
    ``on`` (a select, not a branch, so that batch loops vectorise)."""
    out[0, i] = zs if on else out[0, i]
    out[1, i] = vs if on else out[1, i]
    out[2, i] = zu if on else out[2, i]
    out[3, i] = vu if on else out[3, i]
    out[4, i] = current if on else out[4, i]
    out[5, i] = zs - zu if on else out[5, i]
    out[6, i] = vs - vu if on else out[6, i]


@njit(cache=True, inline="always")
def _store_force_signals(out: NDArray[np.float64], i: int, zs: float, vs: float, zu: float,
                         vu: float, current: float, zr: float, vr: float,
                         plant: NDArray[np.float64], table: NDArray[np.float64]) -> None:
    """Write rows 7-13 of SIGNAL_NAMES (accelerations, forces, road) into column i of out.

    Unconditional: with a select on the car being active, as in ``_store_state_signals``, this
    loop (and a loop storing all 14 rows) does not vectorise; callers restore inactive cars.
    """
    f_susp, f_damper, f_tire = _forces(zs, vs, zu, vu, current, zr, vr, plant, table)
    out[7, i] = -f_susp * plant[P_INV_MS]            # eq. (1)
    out[8, i] = (f_susp + f_tire) * plant[P_INV_MU]  # eq. (2)
    out[9, i] = f_tire
    out[10, i] = zr
    out[11, i] = vr
    out[12, i] = f_damper
    out[13, i] = zu - zr


# Layout of the packed constants of ``advance_cars``: plant | damper table | weights | run.
C_TABLE = N_PLANT
C_WEIGHTS = C_TABLE + TABLE_SIZE
C_DT = C_WEIGHTS + N_COSTS
C_SUBSTEPS = C_DT + 1
C_MAX_PERIODS = C_DT + 2
N_CONSTANTS = C_DT + 3


@njit(cache=True, fastmath={"contract"}, error_model="numpy")
def advance_cars(state, command, active, road, period, constants, signals, history,
                   observation_index, observation, returns, flags, lo, hi):
    """Advance the active cars lo <= i < hi by control period ``period`` (n_sub RK4 steps,
    their commands held); all of them must be at that period (``Simulation`` groups them), so
    that they share the road rows and the loop over cars vectorises.

    Arrays, batch axis last (n cars): state (5, n) [updated]; command (n,) [A]; active (n,)
    bool; road (n_samples, 2, n) height and velocity on the half-step grid (period p covers
    samples 2 p n_sub ... 2 (p + 1) n_sub); constants (N_CONSTANTS,), see
    ``QuarterCarModel.constants``; observation_index (k,) the rows of signals observed.
    Outputs for the active cars (the others are left untouched, except rows 7-13 of signals,
    which are recomputed for every car from its state and road row s: see Simulation.advance):
    signals (N_SIGNALS, n) at the end of the period; history[period] (n, N_RECORDED) the RECORDED_SIGNALS; observation (n, k)
    float32; returns (1 + N_COSTS, n): row 0 the reward, the sum (in COST_NAMES order) of rows
    1.. = -weight * cost term averaged over the physics steps; flags (2, n): terminated
    (non-finite state), truncated (the period count reached max_periods).
    Returns how many of these cars ended their episode.
    """
    plant = constants[:N_PLANT]
    table = constants[C_TABLE:C_WEIGHTS]
    dt = constants[C_DT]
    n_sub = int(constants[C_SUBSTEPS])
    max_periods = int(constants[C_MAX_PERIODS])
    inv_static = 1.0 / plant[P_STATIC]
    inv_stroke = 1.0 / plant[P_STROKE]
    inv_imax = 1.0 / plant[P_IMAX]
    inv_sub = 1.0 / n_sub
    lag = plant[P_TAU] > 0.0
    # Unsigned loop indices: numba then emits no negative-index wraparound, which would keep
    # LLVM from vectorising the loops over cars.
    first = np.uint64(lo)
    last = np.uint64(hi)
    for i in range(first, last):
        if active[i]:
            if not lag:
                state[4, i] = command[i]  # no lag: the command is the applied current
            for q in range(1 + N_COSTS):
                returns[q, i] = 0.0
    s = 2 * period * n_sub
    for _ in range(n_sub):
        for i in range(first, last):  # straight-line code: vectorised over the cars
            zs, vs, zu, vu, current = state[0, i], state[1, i], state[2, i], state[3, i], state[4, i]
            nzs, nvs, nzu, nvu, ncur = _rk4_step(
                zs, vs, zu, vu, current, command[i], road[s, 0, i], road[s, 1, i],
                road[s + 1, 0, i], road[s + 1, 1, i], road[s + 2, 0, i], road[s + 2, 1, i],
                dt, plant, table)
            f_susp, _, f_tire = _forces(nzs, nvs, nzu, nvu, ncur, road[s + 2, 0, i],
                                        road[s + 2, 1, i], plant, table)
            body_acc = -f_susp * plant[P_INV_MS]                          # eq. (1)
            tire_load = f_tire * inv_static
            travel = (nzs - nzu) * inv_stroke
            effort = ncur * inv_imax
            on = active[i]
            state[0, i] = nzs if on else zs
            state[1, i] = nvs if on else vs
            state[2, i] = nzu if on else zu
            state[3, i] = nvu if on else vu
            state[4, i] = ncur if on else current
            returns[1, i] += body_acc * body_acc if on else 0.0
            returns[2, i] += tire_load * tire_load if on else 0.0  # (x ** 2 would not vectorise)
            returns[3, i] += travel * travel if on else 0.0
            returns[4, i] += effort * effort if on else 0.0
        s += 2
    for i in range(first, last):  # vectorised too: selects instead of branches
        _store_state_signals(signals, i, active[i], state[0, i], state[1, i], state[2, i],
                             state[3, i], state[4, i])
    for i in range(first, last):  # every car of the block: see _store_force_signals
        _store_force_signals(signals, i, state[0, i], state[1, i], state[2, i],
                             state[3, i], state[4, i], road[s, 0, i], road[s, 1, i], plant, table)
    for i in range(first, last):  # (a separate loop: fewer arrays per loop, or LLVM gives up)
        on = active[i]
        zs, vs, zu, vu, current = state[0, i], state[1, i], state[2, i], state[3, i], state[4, i]
        r0 = -constants[C_WEIGHTS] * (returns[1, i] * inv_sub)
        r1 = -constants[C_WEIGHTS + 1] * (returns[2, i] * inv_sub)
        r2 = -constants[C_WEIGHTS + 2] * (returns[3, i] * inv_sub)
        r3 = -constants[C_WEIGHTS + 3] * (returns[4, i] * inv_sub)
        returns[0, i] = r0 + r1 + r2 + r3 if on else returns[0, i]
        returns[1, i] = r0 if on else returns[1, i]
        returns[2, i] = r1 if on else returns[2, i]
        returns[3, i] = r2 if on else returns[3, i]
        returns[4, i] = r3 if on else returns[4, i]
        finite = (math.isfinite(zs) & math.isfinite(vs) & math.isfinite(zu)
                  & math.isfinite(vu) & math.isfinite(current))
        flags[0, i] = (not finite) if on else flags[0, i]
        flags[1, i] = (finite & (period + 1 >= max_periods)) if on else flags[1, i]
    ended = 0
    for i in range(first, last):
        if active[i]:
            for q in range(N_RECORDED):
                history[period, i, q] = signals[RECORDED_INDEX[q], i]
            for q in range(observation_index.size):
                observation[i, q] = signals[observation_index[q], i]
            ended += flags[0, i] | flags[1, i]
    return ended


@njit(cache=True, parallel=True)
def _advance_parallel(state, command, active, road, period, constants, signals, history,
                      observation_index, observation, returns, flags):
    """``advance_cars`` over all cars, blocks of BLOCK cars shared among the threads."""
    n = state.shape[1]
    n_blocks = (n + BLOCK - 1) // BLOCK
    ended = 0
    for block in prange(n_blocks):
        lo = block * BLOCK
        hi = lo + BLOCK if lo + BLOCK < n else n
        ended += advance_cars(state, command, active, road, period, constants, signals, history,
                                observation_index, observation, returns, flags, lo, hi)
    return ended


def advance_batch(state, command, active, road, period, constants, signals, history,
                  observation_index, observation, returns, flags, parallel: bool = False) -> int:
    """``advance_cars`` over all n cars; returns episodes ended. With ``parallel`` and at least
    PARALLEL_THRESHOLD cars, blocks of cars go to numba's threads: faster on an idle machine,
    much slower when other processes (an RL learner, say) compete for the cores."""
    n = state.shape[1]
    if parallel and n >= PARALLEL_THRESHOLD:
        return _advance_parallel(state, command, active, road, period, constants, signals,
                                 history, observation_index, observation, returns, flags)
    return advance_cars(state, command, active, road, period, constants, signals, history,
                        observation_index, observation, returns, flags, 0, n)


PARALLEL_THRESHOLD = 256  # cars; below it the serial build is faster
BLOCK = 128               # cars per block (one thread's share at a time)


@njit(cache=True)
def _rhs_batch(state, command, road_height, road_velocity, plant, table, out):
    for i in range(state.shape[1]):
        d = _derivatives(state[0, i], state[1, i], state[2, i], state[3, i], state[4, i], command[i],
                         road_height[i], road_velocity[i], plant, table)
        for j in range(5):
            out[j, i] = d[j]


@njit(cache=True)
def _signals_batch(state, road_height, road_velocity, plant, table, out):
    for i in range(state.shape[1]):
        zs, vs, zu, vu, current = state[0, i], state[1, i], state[2, i], state[3, i], state[4, i]
        _store_state_signals(out, i, True, zs, vs, zu, vu, current)
        _store_force_signals(out, i, zs, vs, zu, vu, current, road_height[i],
                             road_velocity[i], plant, table)


def physics_substeps(control_dt: float, sim_dt: float) -> int:
    """Number of physics steps per control period; raises unless control_dt / sim_dt is whole."""
    control_dt = check_positive("control_dt", control_dt)
    sim_dt = check_positive("sim_dt", sim_dt)
    ratio = control_dt / sim_dt
    n_sub = round(ratio)
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"control_dt ({control_dt!r} s) must be a whole multiple of sim_dt ({sim_dt!r} s); "
            f"their ratio is {ratio!r}. Choose e.g. control_dt = {max(n_sub, 1)} * sim_dt."
        )
    return n_sub


@dataclass(frozen=True)
class QuarterCarModel:
    """A quarter car with its damper: the packed arrays the kernels take and batched calls.

    Attributes
    ----------
    params : QuarterCarParams
        The plant (Table 1 by default).
    damper : Damper
        The damper model (the paper's polynomial MR damper by default).
    """

    params: QuarterCarParams = field(default_factory=QuarterCarParams)
    damper: Damper = field(default_factory=PolynomialMRDamper)

    def __post_init__(self) -> None:
        if not isinstance(self.params, QuarterCarParams):
            raise TypeError(f"params must be a QuarterCarParams, got {type(self.params).__name__}")
        if not isinstance(self.damper, Damper):
            raise TypeError(f"damper must be a Damper, got {type(self.damper).__name__}")
        p = self.params
        plant = np.zeros(N_PLANT)
        plant[[P_MS, P_MU, P_KS, P_KT, P_CT, P_STROKE, P_KSTOP]] = (
            p.sprung_mass, p.unsprung_mass, p.spring_stiffness, p.tire_stiffness,
            p.tire_damping, p.stroke, p.bump_stop_stiffness)
        plant[P_BUMP] = float(p.bump_stops)
        plant[P_LIFT] = float(p.tire_lift_off)
        plant[P_STATIC] = p.static_load
        plant[P_TAU] = self.damper.time_constant
        plant[P_IMAX] = self.damper.max_current
        plant[P_INV_MS] = 1.0 / p.sprung_mass
        plant[P_INV_MU] = 1.0 / p.unsprung_mass
        tau = self.damper.time_constant
        plant[P_INV_TAU] = 1.0 / tau if tau > 0.0 else 0.0
        plant[P_STOP_AT] = p.stroke if p.bump_stops else math.inf
        plant[P_TIRE_FLOOR] = -p.static_load if p.tire_lift_off else -math.inf
        plant.flags.writeable = False
        table = self.damper.table
        table.flags.writeable = False
        object.__setattr__(self, "plant", plant)
        object.__setattr__(self, "table", table)

    plant: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    table: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    @property
    def has_current_lag(self) -> bool:
        """True when the applied current is a state (damper time_constant > 0)."""
        return self.damper.time_constant > 0.0

    def initial_state(self, n: int, road_height: ArrayLike = 0.0) -> NDArray[np.float64]:
        """(5, n) static equilibrium on a road at height ``road_height`` [m], current 0 A."""
        state = np.zeros((len(STATE_NAMES), n))
        state[BODY_POS] = road_height
        state[WHEEL_POS] = road_height
        return state

    def constants(self, sim_dt: float, n_sub: int, max_periods: int,
                  weights: ArrayLike) -> NDArray[np.float64]:
        """The packed constants of ``advance``: plant, damper table, reward weights
        (COST_NAMES order), physics step [s], substeps per period, truncation length."""
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (N_COSTS,):
            raise ValueError(f"weights must have {N_COSTS} entries, got shape {weights.shape}")
        return np.concatenate([self.plant, self.table, weights, [sim_dt, n_sub, max_periods]])

    def _batch(self, state: ArrayLike, *per_car: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        x = np.asarray(state, dtype=np.float64)
        if x.ndim not in (1, 2) or x.shape[0] != len(STATE_NAMES):
            raise ValueError(f"state must have shape (5,) or (5, n), got {x.shape}")
        x2 = np.ascontiguousarray(x.reshape(len(STATE_NAMES), -1))
        n = x2.shape[1]
        return (x2, *(np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=np.float64), (n,)))
                      for a in per_car))

    def rhs(self, state: ArrayLike, command: ArrayLike, road_height: ArrayLike = 0.0,
            road_velocity: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Time derivative of ``state`` ((5,) or (5, n), rows STATE_NAMES) under ``command`` [A]
        and the road height [m] and velocity [m/s] (scalars or (n,))."""
        x, command, road_height, road_velocity = self._batch(state, command, road_height, road_velocity)
        out = np.empty_like(x)
        _rhs_batch(x, command, road_height, road_velocity, self.plant, self.table, out)
        return out.reshape(np.shape(state))

    def signals(self, state: ArrayLike, road_height: ArrayLike = 0.0,
                road_velocity: ArrayLike = 0.0) -> dict[str, NDArray[np.float64]]:
        """Every signal of SIGNAL_NAMES for states (5,) or (5, n) (row 4: the applied current)."""
        x, road_height, road_velocity = self._batch(state, road_height, road_velocity)
        out = np.empty((N_SIGNALS, x.shape[1]))
        _signals_batch(x, road_height, road_velocity, self.plant, self.table, out)
        return {name: out[k].reshape(np.shape(state)[1:]) for k, name in enumerate(SIGNAL_NAMES)}

    def equilibrium(self, current: float) -> NDArray[np.float64]:
        """Static equilibrium (z_r = 0) at a constant current [A], eq. (27)'s X_e plant part.

        The damper's static force F(0, I) = a_0 + b_0 I shifts the body: k_s (z_s - z_u) = -F(0, I),
        while the tire carries nothing dynamic, z_u = 0.
        """
        deflection = -float(self.damper.force(0.0, current)) / self.params.spring_stiffness
        return np.array([deflection, 0.0, 0.0, 0.0, current])

    def linearize(self, state: ArrayLike, command: float, road_height: float = 0.0,
                  road_velocity: float = 0.0, rel_step: float = 1e-6) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Jacobians (A, B) of the right-hand side at ``state``: d(x')/dx and d(x')/d(command).

        Central differences of the one ``rhs`` (so every model option is covered). Without a
        current lag the current is an input held by the command, not a state: A is then 4 x 4
        over (z_s, z_s', z_u, z_u') and B the 4 x 1 effect of the current. With a lag A is 5 x 5.
        """
        x0 = np.asarray(state, dtype=np.float64).copy()
        n_state = 5 if self.has_current_lag else 4
        if not self.has_current_lag:
            x0[CURRENT] = command
        columns = []
        for j in range(n_state + 1):  # the last column is the command
            h = rel_step * max(1.0, abs(x0[j] if j < n_state else command))
            plus, minus = x0.copy(), x0.copy()
            c_plus = c_minus = command
            if j < n_state:
                plus[j] += h
                minus[j] -= h
            else:
                c_plus, c_minus = command + h, command - h
                if not self.has_current_lag:
                    plus[CURRENT], minus[CURRENT] = c_plus, c_minus
            d_plus = self.rhs(plus, c_plus, road_height, road_velocity)
            d_minus = self.rhs(minus, c_minus, road_height, road_velocity)
            columns.append((d_plus - d_minus)[:n_state] / (2.0 * h))
        jac = np.column_stack(columns)
        return jac[:, :n_state], jac[:, n_state:]
