"""Clipped optimal control: an LQR designed for an ideal active force, clipped to the MR damper."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from mr_suspension_env.damper import Damper
from mr_suspension_env.dynamics import QuarterCarModel
from mr_suspension_env.params import QuarterCarParams

from .base import Controller, check_gain

__all__ = ["ClippedLQRController", "LQRDesign", "lqr_design", "solve_lq", "DEFAULT_LQR_WEIGHTS", "LQR_STATE_NAMES"]

#: The LQR state x, as observation signal names: (z_s - z_u, z_s', z_u - z_r, z_u').
LQR_STATE_NAMES = ("deflection", "body_vel", "tire_deflection", "wheel_vel")

#: Default cost weights. The cost is
#:   J = integral of  body_acc z_s''^2 + deflection (z_s - z_u)^2 + tire_deflection (z_u - z_r)^2
#:                    + force u^2  dt
#: body_acc is fixed at 1 and force at 0 (z_s''^2 already penalises u through u / m_s, so R > 0
#: without it); deflection and tire_deflection are tuned by `python -m benchmarks.tuning`
#: (results/tuning/tuning.md: best a_w with DLC <= passive 0 A on the training roads). a_w is
#: flat below tire_deflection ~ 100 / m^2, so the grid's edge, 1, is as good as any smaller value.
DEFAULT_LQR_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"body_acc": 1.0, "deflection": 1.0e2, "tire_deflection": 1.0, "force": 0.0})


@dataclass(frozen=True)
class LQRDesign:
    """The continuous-time LQR of the linearised passive plant.

    Attributes
    ----------
    A, B : arrays (4, 4), (4, 1)
        x' = A x + B u + (road term) in x = (z_s - z_u, z_s', z_u - z_r, z_u'); u [N] is an ideal
        active force between the masses, with the sign of the damper force F (on the body -u,
        on the wheel +u), added to the passive damper linearised at v = 0, 0 A (c0 = dF/dv).
    Q, R, N : the cost weights of x^T Q x + u^T R u + 2 x^T N u (cross terms from z_s'').
    K : array (1, 4)
        Optimal gain, u = -K x.
    P : array (4, 4)
        Solution of the continuous algebraic Riccati equation.
    c0 : float
        The passive damping dF/dv at v = 0, 0 A [N s/m] already in A.
    closed_loop_eigenvalues : array (4,)
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    N: NDArray[np.float64]
    K: NDArray[np.float64]
    P: NDArray[np.float64]
    c0: float
    closed_loop_eigenvalues: NDArray[np.complex128]


def _check_weights(weights: Mapping[str, float] | None) -> dict[str, float]:
    if weights is None:
        return dict(DEFAULT_LQR_WEIGHTS)
    if not isinstance(weights, Mapping):
        raise TypeError(f"weights must be a mapping of {sorted(DEFAULT_LQR_WEIGHTS)} to floats, got {weights!r}")
    unknown = sorted(set(weights) - set(DEFAULT_LQR_WEIGHTS))
    if unknown:
        raise ValueError(f"unknown LQR weight(s) {unknown}; known: {sorted(DEFAULT_LQR_WEIGHTS)}")
    result = dict(DEFAULT_LQR_WEIGHTS)
    for name, value in weights.items():
        result[name] = check_gain(f"weights[{name!r}]", value)
    return result


def lqr_design(params: QuarterCarParams, damper: Damper,
               weights: Mapping[str, float] | None = None) -> LQRDesign:
    """LQR for an ideal active force on the passive plant linearised at rest, 0 A.

    The plant matrices come from the env's own model (``QuarterCarModel.linearize`` of eqs. (1)-(2)
    at the 0 A equilibrium, so the passive damper enters as c0 = dF/dv(0, 0 A) and any tire
    damping is kept), converted from (z_s, z_s', z_u, z_u') with z_r = 0 to
    x = (z_s - z_u, z_s', z_u - z_r, z_u') by x = T z. The comfort output z_s'' = C x + D u (row 2
    of A and B) makes the cost have cross terms: Q = w_a C^T C + diag(w_d, 0, w_t, 0),
    R = w_a D^2 + w_u, N = w_a C^T D, solved by ``scipy.linalg.solve_continuous_are(A, B, Q, R, s=N)``;
    K = R^-1 (B^T P + N^T).
    """
    w = _check_weights(weights)
    model = QuarterCarModel(params, damper)
    a_z, _ = model.linearize(model.equilibrium(0.0), 0.0)   # eqs. (1)-(2) linearised at rest, 0 A
    a_z = a_z[:4, :4]                                        # (a current lag, if any, is not needed)
    ms, mu = params.sprung_mass, params.unsprung_mass
    b_z = np.array([[0.0], [-1.0 / ms], [0.0], [1.0 / mu]])  # u with the sign of F: -u body, +u wheel
    T = np.array([[1.0, 0.0, -1.0, 0.0],                     # x1 = z_s - z_u
                  [0.0, 1.0, 0.0, 0.0],                      # x2 = z_s'
                  [0.0, 0.0, 1.0, 0.0],                      # x3 = z_u - z_r (z_r = 0)
                  [0.0, 0.0, 0.0, 1.0]])                     # x4 = z_u'
    A = T @ a_z @ np.linalg.inv(T)
    B = T @ b_z
    C = A[1:2, :]                                            # z_s'' = C x + D u
    D = B[1:2, :]
    Q = w["body_acc"] * C.T @ C + np.diag([w["deflection"], 0.0, w["tire_deflection"], 0.0])
    R = w["body_acc"] * D.T @ D + np.array([[w["force"]]])
    N = w["body_acc"] * C.T @ D
    if R[0, 0] <= 0.0:
        raise ValueError("the LQR needs weights['body_acc'] > 0 or weights['force'] > 0 (R must be > 0)")
    P, K = solve_lq(A, B, Q, R, N)
    c0 = float(damper.dforce_dv(0.0, 0.0))
    eig = np.linalg.eigvals(A - B @ K)
    return LQRDesign(A=A, B=B, Q=Q, R=R, N=N, K=K, P=P, c0=c0, closed_loop_eigenvalues=eig)


def solve_lq(A: NDArray[np.float64], B: NDArray[np.float64], Q: NDArray[np.float64], R: NDArray[np.float64],
             N: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """P and K of the infinite-horizon LQR of x' = A x + B u with cost x^T Q x + u^T R u
    + 2 x^T N u: ``scipy.linalg.solve_continuous_are(A, B, Q, R, s=N)``, K = R^-1 (B^T P + N^T)."""
    P = scipy.linalg.solve_continuous_are(A, B, Q, R, s=N)
    return P, np.linalg.solve(R, B.T @ P + N.T)


class ClippedLQRController(Controller):
    """Clipped optimal control (Poussot-Vassal et al. 2012; docs/physics.md): an LQR active force, clipped to the damper.

    Design (``lqr_design``, on the env's nominal params): state x = (z_s - z_u, z_s', z_u - z_r,
    z_u'), the passive plant linearised at rest with 0 A (linear damper c0 = dF/dv(0, 0 A)),
    an ideal extra force u between the masses, cost on z_s''^2 (with its cross terms), the
    deflection and the tire deflection. Law:

        u = -K x,      F_des = c0 v + u  (the total force the LQR's model asks of the damper),
        I = current_for_force(F_des, v),  clipped to [0, I_max],    v = z_s' - z_u'.

    ``weights``: a mapping with keys ``body_acc`` [1/(m/s^2)^2], ``deflection`` [1/m^2],
    ``tire_deflection`` [1/m^2], ``force`` [1/N^2]; missing keys take ``DEFAULT_LQR_WEIGHTS``.

    Reads ``deflection``, ``body_vel``, ``tire_deflection`` (not in the default observation: make
    the env with ``observation=(..., "tire_deflection")``) and ``wheel_vel``. Stateless.
    """

    required_signals = LQR_STATE_NAMES

    def __init__(self, env: Any, *, weights: Mapping[str, float] | None = None) -> None:
        super().__init__(env)
        self.weights = _check_weights(weights)
        self.design = lqr_design(self.params, self.damper, self.weights)
        self._k = self.design.K[0].copy()

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        x = np.stack([columns[name] for name in LQR_STATE_NAMES])    # (4, n): the LQR state
        u = -(self._k @ x)                                           # u = -K x
        v = columns["body_vel"] - columns["wheel_vel"]               # v = z_s' - z_u' = x2 - x4
        desired = self.design.c0 * v + u                             # F_des = c0 v + u
        return self._realise(desired, v)                             # clipped to the damper

    def gains(self) -> dict[str, Any]:
        return {"weights": dict(self.weights)}
