"""Sensitivity control, the paper's contribution: eqs. (4)-(15), and its stability, eqs. (16)-(27).

The controller descends the gradient of J = (z_s'')^2 (eq. 4) with respect to the current,
plus a body-velocity term (eq. 5), using only the measured deflection x1 = z_s - z_u and a
nominal model: the body acceleration from eq. (7), the body velocity by integrating it, and the
sensitivity s = dz_s/dI from the second-order ODE (14) integrated online.

``sensitivity_closed_loop_jacobian`` linearises the 7-state closed loop of Section 4 at its
equilibrium (eq. 27) and returns the eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mr_suspension_env.damper import Damper
from mr_suspension_env.dynamics import BODY_VEL, WHEEL_VEL, QuarterCarModel
from mr_suspension_env.params import QuarterCarParams

from .base import Controller, check_choice, check_gain

__all__ = [
    "SensitivityController",
    "PAPER_SENSITIVITY_MU1",
    "PAPER_SENSITIVITY_MU2",
    "DEFAULT_SENSITIVITY_MU1",
    "DEFAULT_SENSITIVITY_MU2",
    "DEFAULT_SENSITIVITY_LEAK",
    "VELOCITY_READINGS",
    "sensitivity_step",
    "sensitivity_closed_loop_rhs",
    "sensitivity_equilibrium",
    "sensitivity_closed_loop_jacobian",
    "ClosedLoopLinearisation",
    "CLOSED_LOOP_STATE_NAMES",
]

#: mu_1 of the paper (Section 5) [A^2 s^3 / m^2]: I' = -2 mu1 z_s'' s'' in A/s.
PAPER_SENSITIVITY_MU1 = 0.5
#: mu_2 of the paper's comparison (Fig. 10) [A/m]: I' = mu2 z_s'.
PAPER_SENSITIVITY_MU2 = 25.0
#: Defaults, tuned by `python -m benchmarks.tuning` (results/tuning/tuning.md: best a_w with DLC <= passive 0 A on the training roads), over mu1 > 0 (mu1 = mu2 = 0 switches the law off). No gain pair
#: beats passive 0 A on comfort there (best: a_w 1.02 x passive 0 A, DLC 0.95 x).
DEFAULT_SENSITIVITY_MU1 = 0.5
DEFAULT_SENSITIVITY_MU2 = 0.0
#: Default leak of the body-velocity integrator [1/s]: 0, the paper's pure integral of eq. (7).
DEFAULT_SENSITIVITY_LEAK = 0.0
#: Readings of the mu_2 term: "signed" w = z_s' (eqs. 22, 27), "absolute" w = |z_s'| (the prose).
VELOCITY_READINGS = ("signed", "absolute")

#: The closed-loop state of Section 4, eq. (16).
CLOSED_LOOP_STATE_NAMES = ("x1 = z_s - z_u", "x2 = z_s'", "x3 = z_u - z_r", "x4 = z_u'",
                           "x5 = I", "x6 = s", "x7 = s'")


def sensitivity_acceleration(s: ArrayLike, s_rate: ArrayLike, v: ArrayLike, current: ArrayLike,
                             sprung_mass: float, spring_stiffness: float, damper: Damper) -> NDArray[np.float64]:
    """s'' from eq. (14): -(F_v(v, I) s' + k_s s + F_I(v)) / m_s, F_v, F_I of eqs. (10)-(11)."""
    c = np.asarray(damper.dforce_dv(v, current), dtype=np.float64)        # eq. (10)
    g = np.asarray(damper.dforce_dcurrent(v), dtype=np.float64)           # eq. (11)
    return -(c * np.asarray(s_rate, dtype=np.float64) + spring_stiffness * np.asarray(s, dtype=np.float64)
             + g) / sprung_mass


def sensitivity_step(s: ArrayLike, s_rate: ArrayLike, v: ArrayLike, current: ArrayLike, dt: float,
                     sprung_mass: float, spring_stiffness: float, damper: Damper
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One step of length dt of the sensitivity ODE (14), m_s s'' + F_v s' + k_s s + F_I = 0.

    Coefficients frozen over the step at the given deflection rate v [m/s] and current [A]:
    F_v = dF/dv(v, I) (eq. 10), F_I = dF/dI(v) (eq. 11). Scheme: the trapezoidal rule
    (Crank-Nicolson) on the frozen linear system y' = M y + f, y = (s, s'),
    (1 - dt/2 M) y_new = (1 + dt/2 M) y_old + dt f, solved in closed form. It is second-order
    accurate and A-stable: for F_v >= 0 (true of the damper models here) it is stable for any
    step, with no numerical damping of the sensitivity oscillation (sqrt(k_s/m_s) = 8 rad/s).

    Returns (s, s', s'') after the step; s'' from eq. (14) at the new s, s'.
    """
    m, k = sprung_mass, spring_stiffness
    c = np.asarray(damper.dforce_dv(v, current), dtype=np.float64)        # eq. (10)
    g = np.asarray(damper.dforce_dcurrent(v), dtype=np.float64)           # eq. (11)
    s = np.asarray(s, dtype=np.float64)
    p = np.asarray(s_rate, dtype=np.float64)
    h = 0.5 * dt
    # right-hand side (1 + dt/2 M) y_old + dt f of eq. (14) in first-order form
    r1 = s + h * p
    r2 = p - h * (k * s + c * p) / m - dt * g / m
    # (1 - dt/2 M) y_new = r:  [[1, -h], [h k/m, 1 + h c/m]] (s, s') = (r1, r2)
    det = 1.0 + h * c / m + h * h * k / m
    s_new = ((1.0 + h * c / m) * r1 + h * r2) / det
    p_new = (r2 - (h * k / m) * r1) / det
    acc_new = sensitivity_acceleration(s_new, p_new, v, current, m, k, damper)  # eq. (14): s''
    return s_new, p_new, acc_new


class SensitivityController(Controller):
    """Sensitivity control, eqs. (4)-(15) of the paper.

    Each control step (dt = control_dt), per batch row, from the measured deflection
    x1 = z_s - z_u only and the current I this controller commanded last step (the observed
    current is not read):

    1. x1' by backward difference, (x1[k] - x1[k-1]) / dt (0 on the first step of an episode,
       where there is no previous sample: the car is taken to start at rest);
    2. z_s'' = -(k_s x1 + F(x1', I)) / m_s, eq. (7), with the nominal m_s, k_s and the damper
       model, evaluated at the middle of the last period, where the backward difference is
       centred (x1 there: the mean of the last two samples); on the first step at x1[0], x1' = 0;
    3. z_s' by integrating that estimate from 0 (the car starts at rest) with the midpoint rule,
       z[k] = z[k-1] + dt z_s''[k - 1/2]; ``leak`` > 0 [1/s] makes it leaky,
       dz/dt = z_s'' - leak z (leak term by the trapezoidal rule, stable for any leak; the pure
       integrator, leak = 0, drifts under model mismatch: the option exists to show it);
    4. the sensitivity ODE (14) m_s s'' + F_v(x1', I) s' + k_s s + F_I(x1') = 0 integrated for
       (s, s') from (0, 0) with ``sensitivity_step`` (trapezoidal rule, A-stable: stable for the
       step), and s'' from (14) at the middle of the period (the mean of the old and new (s, s'),
       which for this scheme is (s'[k] - s'[k-1]) / dt); on the first step s'' = -F_I(0) / m_s;
    5. I' = -2 mu1 z_s'' s'' + mu2 w (eqs. 5, 6, 15), w = z_s' (velocity="signed", eqs. 22 and
       27) or |z_s'| (velocity="absolute", the prose's reading);
    6. I <- clip(I + dt I', 0, I_max): forward Euler of eq. (15) with the integrator state itself
       clamped, so there is no wind-up.

    Because x1' is a backward difference (the mean rate over the last period), freezing the
    coefficients of (7) and (14) at it over that period is a midpoint rule: z_s' and s are
    second-order accurate in dt. The product z_s'' s'' of step 5 (both factors exposed) is that
    of the middle of the last period, half a control period old, where both are consistent.

    Gains: ``mu1`` >= 0, ``mu2`` >= 0, ``leak`` >= 0 [1/s]; ``initial_current`` [A] the
    integrator's value at each episode start (0 A: the env starts at 0 A);
    ``nominal_params`` (a ``QuarterCarParams``, default ``env.unwrapped.params``) supplies m_s
    and k_s of the model; the damper model is the env's. With a damper ``time_constant`` > 0
    the model still takes the commanded current as the applied one (the paper has no lag).

    The online estimates of the last step are exposed per row (copies, None before the first
    ``predict``): ``deflection_rate_estimate``, ``body_acc_estimate``, ``body_vel_estimate``,
    ``sensitivity`` (s), ``sensitivity_rate`` (s'), ``sensitivity_acc`` (s''), ``current_rate``
    (I'), ``current`` (the commanded I).
    """

    required_signals = ("deflection",)

    def __init__(self, env: Any, *, mu1: float = DEFAULT_SENSITIVITY_MU1,
                 mu2: float = DEFAULT_SENSITIVITY_MU2, velocity: str = "signed",
                 leak: float = DEFAULT_SENSITIVITY_LEAK, nominal_params: QuarterCarParams | None = None,
                 initial_current: float = 0.0) -> None:
        super().__init__(env)
        self.mu1 = check_gain("mu1", mu1)
        self.mu2 = check_gain("mu2", mu2)
        self.velocity = check_choice("velocity", velocity, VELOCITY_READINGS)
        self.leak = check_gain("leak", leak)
        if nominal_params is None:
            nominal_params = self.params
        elif not isinstance(nominal_params, QuarterCarParams):
            raise TypeError(f"nominal_params must be a QuarterCarParams or None, got {type(nominal_params).__name__}")
        self.nominal_params = nominal_params
        self.initial_current = check_gain("initial_current", initial_current, maximum=self.max_current)
        self._ms = nominal_params.sprung_mass
        self._ks = nominal_params.spring_stiffness
        self._state_init = {
            "x1_prev": 0.0,                   # x1 at the previous step [m]
            "v": 0.0,                         # x1' estimate [m/s]
            "acc": 0.0,                       # z_s'' estimate, eq. (7), mid-period [m/s^2]
            "vel": 0.0,                       # z_s' estimate [m/s]
            "s": 0.0,                         # s = dz_s/dI [m/A]
            "s_rate": 0.0,                    # s' [m/(s A)]
            "s_acc": 0.0,                     # s'', eq. (14), mid-period [m/(s^2 A)]
            "current_rate": 0.0,              # I' [A/s]
            "current": self.initial_current,  # I, the integrator of eq. (15) [A]
        }

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        st = self._state
        fresh = self._fresh
        dt = self.control_dt
        ms, ks = self._ms, self._ks
        x1 = columns["deflection"]                                  # measured x1 = z_s - z_u
        current = st["current"]                                     # I applied over the last period
        # 1. x1' by backward difference; 0 on the first step of an episode
        v = np.where(fresh, 0.0, (x1 - st["x1_prev"]) / dt)
        # 2. eq. (7) at the middle of the last period, where x1' is centred:
        #    z_s'' = -(k_s x1 + f_mr(x1', I)) / m_s with x1 the mean of the last two samples
        x1_mid = np.where(fresh, x1, 0.5 * (x1 + st["x1_prev"]))
        force = np.asarray(self.damper.force(v, current), dtype=np.float64)   # eq. (3)
        acc = -(ks * x1_mid + force) / ms
        # 3. z_s' = integral of (7) by the midpoint rule, leaky: dz/dt = z_s'' - leak z
        #    (leak term trapezoidal); z = 0 at the start (the car starts at rest)
        h = 0.5 * dt * self.leak
        vel = ((1.0 - h) * st["vel"] + dt * acc) / (1.0 + h)
        vel = np.where(fresh, 0.0, vel)
        # 4. eq. (14): m_s s'' + F_v s' + k_s s + F_I = 0, one trapezoidal step (s = s' = 0 at the start)
        s, s_rate, _ = sensitivity_step(st["s"], st["s_rate"], v, current, dt, ms, ks, self.damper)
        #    s'' at the middle of the period, like z_s'': for the trapezoidal step it is exactly
        #    (14) at the mean of the old and new (s, s'), i.e. the mean slope (s'[k] - s'[k-1]) / dt
        s_acc = (s_rate - st["s_rate"]) / dt
        s = np.where(fresh, 0.0, s)
        s_rate = np.where(fresh, 0.0, s_rate)
        s_acc = np.where(fresh, -np.asarray(self.damper.dforce_dcurrent(v)) / ms, s_acc)  # (14) at s = s' = 0
        # 5. eq. (15): I' = -2 mu1 z_s'' s'' + mu2 w,  w = z_s' (eqs. 22, 27) or |z_s'|
        w = vel if self.velocity == "signed" else np.abs(vel)
        current_rate = -2.0 * self.mu1 * acc * s_acc + self.mu2 * w
        # 6. I integrated (forward Euler) and the integrator state clamped to [0, I_max]: no wind-up
        new_current = np.clip(current + dt * current_rate, 0.0, self.max_current)
        st["x1_prev"][:] = x1
        st["v"][:] = v
        st["acc"][:] = acc
        st["vel"][:] = vel
        st["s"][:] = s
        st["s_rate"][:] = s_rate
        st["s_acc"][:] = s_acc
        st["current_rate"][:] = current_rate
        st["current"][:] = new_current
        return new_current.copy()

    # -- online estimates (per row, copies; None before the first predict) -------------------
    @property
    def deflection_rate_estimate(self) -> NDArray[np.float64] | None:
        """x1' estimate (backward difference) [m/s]."""
        return self._state_view("v")

    @property
    def body_acc_estimate(self) -> NDArray[np.float64] | None:
        """z_s'' estimate, eq. (7), at the middle of the last control period [m/s^2]."""
        return self._state_view("acc")

    @property
    def body_vel_estimate(self) -> NDArray[np.float64] | None:
        """z_s' estimate, the (leaky) integral of eq. (7) [m/s]."""
        return self._state_view("vel")

    @property
    def sensitivity(self) -> NDArray[np.float64] | None:
        """s = dz_s/dI from eq. (14) [m/A]."""
        return self._state_view("s")

    @property
    def sensitivity_rate(self) -> NDArray[np.float64] | None:
        """s' = dz_s'/dI [m/(s A)]."""
        return self._state_view("s_rate")

    @property
    def sensitivity_acc(self) -> NDArray[np.float64] | None:
        """s'' = dz_s''/dI from eq. (14), at the middle of the last control period [m/(s^2 A)]."""
        return self._state_view("s_acc")

    @property
    def current_rate(self) -> NDArray[np.float64] | None:
        """I' of eq. (15) [A/s] (before the clamp)."""
        return self._state_view("current_rate")

    @property
    def current(self) -> NDArray[np.float64] | None:
        """The commanded current, the clamped integrator state of eq. (15) [A]."""
        return self._state_view("current")

    def gains(self) -> dict[str, Any]:
        return {"mu1": self.mu1, "mu2": self.mu2, "velocity": self.velocity, "leak": self.leak,
                "initial_current": self.initial_current}


# --------------------------------------------------------------------------- Section 4: stability

def sensitivity_closed_loop_rhs(X: ArrayLike, params: QuarterCarParams, damper: Damper,
                                mu1: float = PAPER_SENSITIVITY_MU1, mu2: float = PAPER_SENSITIVITY_MU2,
                                *, velocity: str = "signed") -> NDArray[np.float64]:
    """X' of the 7-state closed loop of Section 4 (eqs. 16-26), continuous time, z_r = 0.

    X = (x1, ..., x7) = (z_s - z_u, z_s', z_u - z_r, z_u', I, s, s'), eq. (16). The plant part
    is the env's own right-hand side (``QuarterCarModel.rhs`` of eqs. (1)-(2), with z_s = x1 + x3,
    z_u = x3), the current follows eq. (15) with perfect estimates (no clamp: the interior of
    [0, I_max]), and (s, s') follow eq. (14).
    """
    x = np.asarray(X, dtype=np.float64)
    if x.shape != (7,):
        raise ValueError(f"X must have shape (7,), got {x.shape}")
    check_choice("velocity", velocity, VELOCITY_READINGS)
    x1, x2, x3, x4, x5, x6, x7 = x
    model = QuarterCarModel(params, damper)
    plant_state = np.array([x1 + x3, x2, x3, x4, x5])          # (z_s, z_s', z_u, z_u', I), z_r = 0
    dz = model.rhs(plant_state, x5)                             # eqs. (1)-(2); command = I: no lag
    body_acc, wheel_acc = dz[BODY_VEL], dz[WHEEL_VEL]            # d/dt of the velocity rows
    v = x2 - x4                                                 # deflection rate
    s_acc = float(sensitivity_acceleration(x6, x7, v, x5, params.sprung_mass,
                                           params.spring_stiffness, damper))  # eq. (14)
    w = x2 if velocity == "signed" else abs(x2)
    return np.array([
        x2 - x4,                                                # x1' = z_s' - z_u'
        body_acc,                                               # x2' = z_s'', eq. (1)
        x4,                                                     # x3' = z_u' - z_r' (z_r' = 0)
        wheel_acc,                                              # x4' = z_u'', eq. (2)
        -2.0 * mu1 * body_acc * s_acc + mu2 * w,                # x5' = I', eq. (15)
        x7,                                                     # x6' = s'
        s_acc,                                                  # x7' = s'', eq. (14)
    ])


def sensitivity_equilibrium(params: QuarterCarParams, damper: Damper, current: float) -> NDArray[np.float64]:
    """X_e = [-(a0 + b0 x5)/k_s, 0, 0, 0, x5, -b0/k_s, 0] (Section 4) for x5 = ``current``, with
    a0 + b0 x5 = F(0, x5) and b0 = dF/dI(0) of the damper model."""
    ks = params.spring_stiffness
    static_force = float(damper.force(0.0, current))             # a0 + b0 x5
    b0 = float(damper.dforce_dcurrent(0.0))                       # b0
    return np.array([-static_force / ks, 0.0, 0.0, 0.0, float(current), -b0 / ks, 0.0])


@dataclass(frozen=True)
class ClosedLoopLinearisation:
    """The closed loop of Section 4 linearised at its equilibrium (eq. 27).

    Attributes
    ----------
    current : float
        x5 of the equilibrium [A].
    equilibrium : (7,) X_e.
    residual : (7,) the right-hand side at X_e (zero at an equilibrium).
    jacobian : (7, 7) dX'/dX at X_e, central differences.
    eigenvalues : (7,) complex, sorted by real part, largest first.
    """

    current: float
    equilibrium: NDArray[np.float64]
    residual: NDArray[np.float64]
    jacobian: NDArray[np.float64]
    eigenvalues: NDArray[np.complex128]

    def zero_eigenvalue_count(self, tol: float = 1e-6) -> int:
        """How many eigenvalues have |lambda| <= tol * max(1, ||J||)."""
        scale = max(1.0, float(np.linalg.norm(self.jacobian, 2)))
        return int(np.sum(np.abs(self.eigenvalues) <= tol * scale))

    def is_paper_claim_true(self, tol: float = 1e-6) -> bool:
        """The paper's claim: one zero eigenvalue, every other with a negative real part."""
        scale = max(1.0, float(np.linalg.norm(self.jacobian, 2)))
        small = np.abs(self.eigenvalues) <= tol * scale
        return int(small.sum()) == 1 and bool(np.all(self.eigenvalues[~small].real < 0.0))


def sensitivity_closed_loop_jacobian(params: QuarterCarParams, damper: Damper, current: float,
                                     mu1: float = PAPER_SENSITIVITY_MU1,
                                     mu2: float = PAPER_SENSITIVITY_MU2, *, velocity: str = "signed",
                                     rel_step: float = 1e-6) -> ClosedLoopLinearisation:
    """Linearise ``sensitivity_closed_loop_rhs`` at X_e(current) by central differences (eq. 27).

    Step for state j: rel_step * max(1, |x_j|). With velocity="absolute" the term mu2 |x2| has no
    derivative at x2 = 0; the central difference then gives its symmetric part, 0.
    Returns a ``ClosedLoopLinearisation`` (Jacobian, eigenvalues, equilibrium and its residual).
    """
    current = check_gain("current", current, maximum=float(damper.max_current))
    mu1 = check_gain("mu1", mu1)
    mu2 = check_gain("mu2", mu2)
    check_gain("rel_step", rel_step, positive=True)
    x_e = sensitivity_equilibrium(params, damper, current)

    def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return sensitivity_closed_loop_rhs(x, params, damper, mu1, mu2, velocity=velocity)

    residual = f(x_e)
    jac = np.empty((7, 7))
    for j in range(7):
        step = rel_step * max(1.0, abs(x_e[j]))
        plus, minus = x_e.copy(), x_e.copy()
        plus[j] += step
        minus[j] -= step
        jac[:, j] = (f(plus) - f(minus)) / (2.0 * step)
    eig = np.linalg.eigvals(jac)
    eig = eig[np.lexsort((eig.imag, -eig.real))]
    return ClosedLoopLinearisation(current=float(current), equilibrium=x_e, residual=residual,
                                   jacobian=jac, eigenvalues=eig)
