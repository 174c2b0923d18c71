"""The one batched dynamics core: eqs. (1)-(2), fixed-step RK4, over a batch of n cars.

State of each car (SI units, from static equilibrium), columns of an array of shape (n, 5):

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
import types
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from .damper import Damper, PolynomialMRDamper, damper_force
from .params import QuarterCarParams, check_positive

__all__ = [
    "STATE_NAMES",
    "SIGNAL_NAMES",
    "COST_NAMES",
    "QuarterCarModel",
    "physics_substeps",
]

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

# Layout of the packed plant vector passed to the kernels.
(P_MS, P_MU, P_KS, P_KT, P_CT, P_STROKE, P_KSTOP, P_BUMP, P_LIFT,
 P_STATIC, P_TAU, P_IMAX, P_INV_MS, P_INV_MU, P_INV_TAU) = range(15)
N_PLANT = 15


@njit(cache=True, inline="always")
def _forces(zs: float, vs: float, zu: float, vu: float, current: float, zr: float, vr: float,
            plant: NDArray[np.float64], table: NDArray[np.float64]) -> tuple[float, float, float]:
    """(suspension force on the body, downward [N]; damper force [N]; dynamic tire force [N])."""
    deflection = zs - zu
    f_damper = damper_force(vs - vu, current, table)                     # f_mr of eq. (3)
    f_spring = plant[P_KS] * deflection                                 # k_s (z_s - z_u)
    if plant[P_BUMP] != 0.0:                                            # elastic bump stops
        excess = abs(deflection) - plant[P_STROKE]
        if excess > 0.0:
            f_spring += math.copysign(plant[P_KSTOP] * excess, deflection)
    f_tire = plant[P_KT] * (zr - zu) + plant[P_CT] * (vr - vu)         # -k_t (z_u - z_r) of eq. (2)
    if plant[P_LIFT] != 0.0 and f_tire < -plant[P_STATIC]:            # the tire cannot pull
        f_tire = -plant[P_STATIC]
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


@njit(cache=True)
def _write_signals(zs: float, vs: float, zu: float, vu: float, current: float, zr: float, vr: float,
                   plant: NDArray[np.float64], table: NDArray[np.float64],
                   out: NDArray[np.float64], row: int) -> None:
    """Fill out[row] (SIGNAL_NAMES order) for one state at road (zr, vr)."""
    f_susp, f_damper, f_tire = _forces(zs, vs, zu, vu, current, zr, vr, plant, table)
    out[row, 0] = zs
    out[row, 1] = vs
    out[row, 2] = zu
    out[row, 3] = vu
    out[row, 4] = current
    out[row, 5] = zs - zu
    out[row, 6] = vs - vu
    out[row, 7] = -f_susp * plant[P_INV_MS]
    out[row, 8] = (f_susp + f_tire) * plant[P_INV_MU]
    out[row, 9] = f_tire
    out[row, 10] = zr
    out[row, 11] = vr
    out[row, 12] = f_damper
    out[row, 13] = zu - zr


def _advance_impl(state, command, active, road_height, road_velocity, step_index, n_sub, dt, plant,
                  table, signals, costs, finite):
    """Advance every car by one control period of n_sub RK4 steps with its command held.

    road_height/road_velocity: (n_samples, n) samples on the half-step grid (time-major, so a
    step reads the batch contiguously); car i's control period number step_index[i] covers
    physics steps step_index[i]*n_sub ... + n_sub - 1. Writes the end-of-period signals, the
    period-averaged cost terms (COST_NAMES) and a finiteness flag, and counts the period in
    step_index. Cars with active[i] False are left untouched.
    """
    n = state.shape[0]
    inv_static = 1.0 / plant[P_STATIC]
    inv_stroke = 1.0 / plant[P_STROKE]
    inv_imax = 1.0 / plant[P_IMAX]
    lag = plant[P_TAU] > 0.0
    for i in prange(n):
        if not active[i]:
            continue
        cmd = command[i]
        zs, vs, zu, vu = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
        current = state[i, 4] if lag else cmd  # no lag: the command is the applied current
        acc_sum = 0.0
        tire_sum = 0.0
        travel_sum = 0.0
        effort_sum = 0.0
        base = 2 * step_index[i] * n_sub
        for j in range(n_sub):
            s = base + 2 * j
            zs, vs, zu, vu, current = _rk4_step(
                zs, vs, zu, vu, current, cmd, road_height[s, i], road_velocity[s, i],
                road_height[s + 1, i], road_velocity[s + 1, i], road_height[s + 2, i],
                road_velocity[s + 2, i], dt, plant, table)
            f_susp, _, f_tire = _forces(zs, vs, zu, vu, current, road_height[s + 2, i],
                                        road_velocity[s + 2, i], plant, table)
            body_acc = -f_susp * plant[P_INV_MS]                          # eq. (1)
            acc_sum += body_acc * body_acc
            tire_sum += (f_tire * inv_static) ** 2
            travel_sum += ((zs - zu) * inv_stroke) ** 2
            effort_sum += (current * inv_imax) ** 2
        state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4] = zs, vs, zu, vu, current
        s_end = base + 2 * n_sub
        _write_signals(zs, vs, zu, vu, current, road_height[s_end, i], road_velocity[s_end, i],
                       plant, table, signals, i)
        costs[i, 0] = acc_sum / n_sub
        costs[i, 1] = tire_sum / n_sub
        costs[i, 2] = travel_sum / n_sub
        costs[i, 3] = effort_sum / n_sub
        step_index[i] += 1
        finite[i] = (math.isfinite(zs) and math.isfinite(vs) and math.isfinite(zu)
                     and math.isfinite(vu) and math.isfinite(current))


# One source, compiled twice: serial for small batches (no thread start-up cost per call) and
# threaded over the batch axis for large ones.
# (The parallel build gets its own function object and name so that numba's on-disk cache
# keeps the two builds apart.)
_advance_serial = njit(cache=True)(_advance_impl)
_advance_parallel = njit(cache=True, parallel=True)(
    types.FunctionType(_advance_impl.__code__, _advance_impl.__globals__, "_advance_parallel"))
_advance_parallel.py_func.__qualname__ = "_advance_parallel"

PARALLEL_THRESHOLD = 64


@njit(cache=True)
def _rhs_batch(state, command, road_height, road_velocity, plant, table, out):
    for i in range(state.shape[0]):
        x = state[i]
        d = _derivatives(x[0], x[1], x[2], x[3], x[4], command[i], road_height[i], road_velocity[i],
                         plant, table)
        for j in range(5):
            out[i, j] = d[j]


@njit(cache=True)
def _signals_batch(state, road_height, road_velocity, plant, table, out):
    for i in range(state.shape[0]):
        _write_signals(state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4],
                       road_height[i], road_velocity[i], plant, table, out, i)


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
        """(n, 5) static equilibrium on a road at height ``road_height`` [m], current 0 A."""
        state = np.zeros((n, len(STATE_NAMES)))
        state[:, BODY_POS] = road_height
        state[:, WHEEL_POS] = road_height
        return state

    def advance(self, state: NDArray[np.float64], command: NDArray[np.float64],
                active: NDArray[np.bool_], road_height: NDArray[np.float64], road_velocity: NDArray[np.float64],
                step_index: NDArray[np.int64], n_sub: int, sim_dt: float,
                signals: NDArray[np.float64], costs: NDArray[np.float64], finite: NDArray[np.bool_]) -> None:
        """One control period for each active car (see ``_advance_impl``); arrays are updated in place.

        No validation here: this is the hot path, the envs validate once at construction.
        """
        kernel = _advance_parallel if state.shape[0] >= PARALLEL_THRESHOLD else _advance_serial
        kernel(state, command, active, road_height, road_velocity, step_index, n_sub, sim_dt,
               self.plant, self.table, signals, costs, finite)

    def rhs(self, state: ArrayLike, command: ArrayLike, road_height: ArrayLike = 0.0,
            road_velocity: ArrayLike = 0.0) -> NDArray[np.float64]:
        """Time derivative of ``state`` ((5,) or (n, 5)) under ``command`` [A] and the road."""
        x = np.atleast_2d(np.asarray(state, dtype=np.float64))
        n = x.shape[0]
        out = np.empty_like(x)
        _rhs_batch(np.ascontiguousarray(x), *(np.broadcast_to(np.asarray(a, float), (n,)).copy()
                                                for a in (command, road_height, road_velocity)),
                   self.plant, self.table, out)
        return out.reshape(np.shape(state))

    def signals(self, state: ArrayLike, road_height: ArrayLike = 0.0,
                road_velocity: ArrayLike = 0.0) -> dict[str, NDArray[np.float64]]:
        """Every signal of SIGNAL_NAMES for states (5,) or (n, 5) (column 4: the applied current)."""
        x = np.atleast_2d(np.asarray(state, dtype=np.float64))
        n = x.shape[0]
        out = np.empty((n, N_SIGNALS))
        _signals_batch(np.ascontiguousarray(x), *(np.broadcast_to(np.asarray(a, float), (n,)).copy()
                                                   for a in (road_height, road_velocity)),
                       self.plant, self.table, out)
        return {name: out[:, k].reshape(np.shape(state)[:-1]) for k, name in enumerate(SIGNAL_NAMES)}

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
