"""The one batched dynamics core: eqs. (1)-(2), fixed-step RK4, over a batch of n cars.

State of each car (SI units, from static equilibrium): the rows of an array of shape (5, n)
(structure of arrays: the batch is the last, contiguous axis, so the kernels vectorise over it):

    body_pos   z_s  [m]      body_vel   z_s' [m/s]
    wheel_pos  z_u  [m]      wheel_vel  z_u' [m/s]
    current    I    [A]      the current applied in the damper coil

With no current lag the applied current equals the command held over the control period; with a
lag (damper ``time_constant`` > 0) it follows dI/dt = (I_command - I) / time_constant.

The road enters at RK4's nodes t, t + dt/2 and t + dt (the half-step grid), so that the
midpoint evaluations read the exact road. These compiled functions are the only implementation
of the equations of motion: the batch kernel (``kernel.py``) that both envs step, and the
batched ``QuarterCarModel.rhs`` / ``signals`` / ``linearize`` used by controllers and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from .damper import TABLE_SIZE, Damper, PolynomialMRDamper, damper_force
from .params import QuarterCarParams, check_positive

__all__ = [
    "STATE_NAMES",
    "SIGNAL_NAMES",
    "COST_NAMES",
    "Physics",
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
#: except the comfort terms): comfort (z_s'')^2 [m^2/s^4], road holding (tire_force / static
#: load)^2, working space (deflection / stroke)^2, effort (current / max_current)^2, comfort_wk
#: a_w^2 [m^2/s^4] (z_s'' through the ISO 2631-1 Wk filter, run at the physics rate).
COST_NAMES: tuple[str, ...] = ("comfort", "road_holding", "working_space", "effort", "comfort_wk")
N_COSTS = len(COST_NAMES)


class Physics(NamedTuple):
    """The quarter car's constants as the compiled functions read them (SI units). Floats
    only, so that numba passes it by value (the damper's table travels beside it)."""

    inv_sprung_mass: float             # 1 / m_s [1/kg]
    inv_unsprung_mass: float           # 1 / m_u [1/kg]
    spring_stiffness: float            # k_s [N/m]
    tire_stiffness: float              # k_t [N/m]
    tire_damping: float                # c_t [N s/m]
    stop_at: float                     # deflection where the bump stops engage [m] (inf: none)
    stop_stiffness: float              # bump-stop stiffness [N/m]
    tire_floor: float                  # least dynamic tire force: -static load, or -inf
    inv_time_constant: float           # 1 / tau of the current lag [1/s] (0: no lag)


@njit(cache=True, inline="always")
def _forces(zs: float, vs: float, zu: float, vu: float, current: float, zr: float, vr: float,
            physics: Physics, table: NDArray[np.float64]) -> tuple[float, float, float]:
    """(suspension force on the body, downward [N]; damper force [N]; dynamic tire force [N])."""
    deflection = zs - zu
    f_damper = damper_force(vs - vu, current, table)    # f_mr of eq. (3)
    # k_s (z_s - z_u), plus the bump stops beyond the stroke (stop_at = inf when disabled;
    # written without branches so the batch loop vectorises)
    excess = abs(deflection) - physics.stop_at
    excess = excess if excess > 0.0 else 0.0
    f_spring = (physics.spring_stiffness * deflection
                + math.copysign(physics.stop_stiffness * excess, deflection))
    # -k_t (z_u - z_r) of eq. (2); with lift-off the contact force cannot pull (tire_floor is
    # minus the static load, else -inf)
    f_tire = physics.tire_stiffness * (zr - zu) + physics.tire_damping * (vr - vu)
    f_tire = f_tire if f_tire > physics.tire_floor else physics.tire_floor
    return f_spring + f_damper, f_damper, f_tire


@njit(cache=True, inline="always")
def _derivatives(zs: float, vs: float, zu: float, vu: float, current: float, command: float,
                 zr: float, vr: float, physics: Physics, table: NDArray[np.float64]
                 ) -> tuple[float, float, float, float, float]:
    """Time derivatives of (z_s, z_s', z_u, z_u', I)."""
    f_susp, _, f_tire = _forces(zs, vs, zu, vu, current, zr, vr, physics, table)
    body_acc = -f_susp * physics.inv_sprung_mass                       # eq. (1)
    wheel_acc = (f_susp + f_tire) * physics.inv_unsprung_mass          # eq. (2)
    current_rate = (command - current) * physics.inv_time_constant     # coil lag (0 if none)
    return vs, body_acc, vu, wheel_acc, current_rate


@njit(cache=True, inline="always")
def _rk4_step(zs: float, vs: float, zu: float, vu: float, current: float, command: float,
              zr0: float, vr0: float, zr1: float, vr1: float, zr2: float, vr2: float, dt: float,
              physics: Physics, table: NDArray[np.float64]
              ) -> tuple[float, float, float, float, float]:
    """One classical RK4 step of length dt; road at t, t + dt/2, t + dt. Returns the new state."""
    h2 = 0.5 * dt
    a = _derivatives(zs, vs, zu, vu, current, command, zr0, vr0, physics, table)
    b = _derivatives(zs + h2 * a[0], vs + h2 * a[1], zu + h2 * a[2], vu + h2 * a[3],
                     current + h2 * a[4], command, zr1, vr1, physics, table)
    c = _derivatives(zs + h2 * b[0], vs + h2 * b[1], zu + h2 * b[2], vu + h2 * b[3],
                     current + h2 * b[4], command, zr1, vr1, physics, table)
    d = _derivatives(zs + dt * c[0], vs + dt * c[1], zu + dt * c[2], vu + dt * c[3],
                     current + dt * c[4], command, zr2, vr2, physics, table)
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
                         vu: float, current: float, zr: float, vr: float, physics: Physics,
                         table: NDArray[np.float64]) -> None:
    """Write rows 7-13 of SIGNAL_NAMES (accelerations, forces, road) into column i of out.

    Unconditional: with a select on the car being active, as in ``_store_state_signals``, this
    loop does not vectorise; inactive cars get the same values again from their unchanged state.
    """
    f_susp, f_damper, f_tire = _forces(zs, vs, zu, vu, current, zr, vr, physics, table)
    out[7, i] = -f_susp * physics.inv_sprung_mass                  # eq. (1)
    out[8, i] = (f_susp + f_tire) * physics.inv_unsprung_mass      # eq. (2)
    out[9, i] = f_tire
    out[10, i] = zr
    out[11, i] = vr
    out[12, i] = f_damper
    out[13, i] = zu - zr


@njit(cache=True)
def _rhs_batch(state, command, road_height, road_velocity, physics, table, out):
    for i in range(state.shape[1]):
        d = _derivatives(state[0, i], state[1, i], state[2, i], state[3, i], state[4, i],
                         command[i], road_height[i], road_velocity[i], physics, table)
        for j in range(5):
            out[j, i] = d[j]


@njit(cache=True)
def _signals_batch(state, road_height, road_velocity, physics, table, out):
    for i in range(state.shape[1]):
        zs, vs, zu, vu, current = state[0, i], state[1, i], state[2, i], state[3, i], state[4, i]
        _store_state_signals(out, i, True, zs, vs, zu, vu, current)
        _store_force_signals(out, i, zs, vs, zu, vu, current, road_height[i],
                             road_velocity[i], physics, table)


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
    """A quarter car with its damper: the ``Physics`` bundle the kernels take, and batched calls.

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
        tau = self.damper.time_constant
        table = self.damper.table
        if table.shape != (TABLE_SIZE,):
            raise ValueError(f"{type(self.damper).__name__}.table must have shape ({TABLE_SIZE},) "
                             f"(the layout in damper.py: coefficients, v_fit, edge slopes), got "
                             f"{table.shape}")
        table.flags.writeable = False
        physics = Physics(
            inv_sprung_mass=1.0 / p.sprung_mass,
            inv_unsprung_mass=1.0 / p.unsprung_mass, spring_stiffness=p.spring_stiffness,
            tire_stiffness=p.tire_stiffness, tire_damping=p.tire_damping,
            stop_at=p.stroke if p.bump_stops else math.inf,
            stop_stiffness=p.bump_stop_stiffness,
            tire_floor=-p.static_load if p.tire_lift_off else -math.inf,
            inv_time_constant=1.0 / tau if tau > 0.0 else 0.0)
        object.__setattr__(self, "physics", physics)
        object.__setattr__(self, "table", table)

    physics: Physics = field(init=False, repr=False, compare=False)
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
        _rhs_batch(x, command, road_height, road_velocity, self.physics, self.table, out)
        return out.reshape(np.shape(state))

    def signals(self, state: ArrayLike, road_height: ArrayLike = 0.0,
                road_velocity: ArrayLike = 0.0) -> dict[str, NDArray[np.float64]]:
        """Every signal of SIGNAL_NAMES for states (5,) or (5, n) (row 4: the applied current)."""
        x, road_height, road_velocity = self._batch(state, road_height, road_velocity)
        out = np.empty((N_SIGNALS, x.shape[1]))
        _signals_batch(x, road_height, road_velocity, self.physics, self.table, out)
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
