"""Clipped LQ-optimal control with road preview: the clipped LQR plus a feedforward of the road
ahead, as a preview sensor (camera, lidar) measures it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from .base import check_gain
from .lqr import LQR_STATE_NAMES, ClippedLQRController, LQRDesign

__all__ = ["PreviewLQRController", "preview_gains", "preview_kernel", "trapezoid_weights"]


def preview_gains(design: LQRDesign, road_input: NDArray[np.float64],
                  offsets: NDArray[np.float64]) -> NDArray[np.float64]:
    """Feedforward gains h_j of the road velocity at times ``offsets`` [s] ahead (0 first, equally
    spaced): u_ff = -sum_j h_j z_r'(t + tau_j), the trapezoid rule on

        u_ff(t) = -R^-1 B^T integral_0^T exp(A_c^T tau) P E z_r'(t + tau) dtau,   A_c = A - B K,

    the LQ-optimal response to a disturbance known over [t, t + T] and zero beyond (the
    co-state of the Riccati solution P driven by P E w). ``road_input`` is E (4,), x' = A x +
    B u + E z_r'. Units: N per (m/s)."""
    if offsets.size < 2:
        return np.zeros(offsets.size)
    step = float(offsets[1] - offsets[0])
    if offsets[0] != 0.0 or not np.allclose(np.diff(offsets), step, rtol=1e-9, atol=0.0):
        raise ValueError(f"offsets must start at 0 and be equally spaced, got {offsets!r}")
    kernel = preview_kernel(design.A - design.B @ design.K, design.B, design.R, design.P,
                            np.asarray(road_input, dtype=np.float64)[:, None], offsets)[:, 0, 0]
    return kernel * trapezoid_weights(offsets)


def preview_kernel(a_closed: NDArray[np.float64], b: NDArray[np.float64], r: NDArray[np.float64],
                   p: NDArray[np.float64], road_input: NDArray[np.float64],
                   offsets: NDArray[np.float64]) -> NDArray[np.float64]:
    """G(tau) = R^-1 B^T exp(A_c^T tau) P E at each of the increasing ``offsets`` tau >= 0 [s]:
    (offsets, inputs, disturbances), the integrand of the LQ-optimal feedforward
    u_ff(t) = -integral G(tau) w(t + tau) dtau for a disturbance w known ahead."""
    offsets = np.asarray(offsets, dtype=np.float64)
    if offsets.size and (offsets[0] < 0.0 or np.any(np.diff(offsets) < 0.0)):
        raise ValueError(f"offsets must be increasing and >= 0, got {offsets!r}")
    r_inv_bt = np.linalg.solve(r, b.T)
    costate = scipy.linalg.expm(a_closed.T * offsets[0]) @ p @ road_input if offsets.size else p @ road_input
    kernel = np.empty((offsets.size, b.shape[1], road_input.shape[1]))
    for j in range(offsets.size):
        if j:
            costate = scipy.linalg.expm(a_closed.T * (offsets[j] - offsets[j - 1])) @ costate
        kernel[j] = r_inv_bt @ costate
    return kernel


def trapezoid_weights(offsets: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weights of the trapezoid rule on the increasing nodes ``offsets`` (zeros for one node)."""
    weights = np.zeros(offsets.size)
    if offsets.size > 1:
        gaps = np.diff(offsets)
        weights[:-1] += 0.5 * gaps
        weights[1:] += 0.5 * gaps
    return weights


class PreviewLQRController(ClippedLQRController):
    """The clipped LQR (``ClippedLQRController``) with the road ahead as a known disturbance.

    Design: the same linear quarter car (the damper's 0 A slope c0 = dF/dv(0, 0 A)) and cost;
    the road velocity z_r' enters x' = A x + B u + E z_r' with E = (0, 0, -1, c_t / m_u) in
    x = (z_s - z_u, z_s', z_u - z_r, z_u'). The LQ-optimal force for a road known over the
    preview window [t, t + T] (and zero beyond) is u = -K x - sum_j h_j z_r'(t + tau_j)
    (``preview_gains``), clipped to the damper as the clipped LQR: I = current_for_force(c0 v + u, v).
    With no preview (``preview_time=0``) it is exactly the clipped LQR.

    Reads the clipped LQR's signals, ``road_velocity`` and the preview entries
    ``road_velocity_preview_j`` (make the env with ``observation=(..., "road_velocity",
    "road_velocity_preview")`` and ``preview_time``). ``preview_time`` [s]: how far ahead to
    use (default: the env's whole preview; 0: none). Sees the road ahead: not a feedback law.
    """

    sees_road_ahead = True

    def __init__(self, env: Any, *, weights: Mapping[str, float] | None = None,
                 preview_time: float | None = None) -> None:
        super().__init__(env, weights=weights)
        offsets = np.asarray(self.preview_offsets, dtype=np.float64)
        if preview_time is None:
            horizon = float(offsets[-1]) if offsets.size else 0.0
        else:
            horizon = check_gain("preview_time", preview_time)
            farthest = float(offsets[-1]) if offsets.size else 0.0
            if horizon > farthest * (1.0 + 1e-12):
                raise ValueError(
                    f"preview_time {horizon!r} s is beyond the env's preview ({farthest!r} s): make the "
                    f"env with observation=(..., 'road_velocity', 'road_velocity_preview') and "
                    f"preview_time >= {horizon!r}")
        used = int(np.count_nonzero(offsets <= horizon * (1.0 + 1e-12))) if horizon > 0.0 else 0
        self.preview_time = horizon
        self._preview_names = tuple(f"road_velocity_preview_{j + 1}" for j in range(used))
        if used:
            self._columns.update(self._find_columns(("road_velocity", *self._preview_names)))
        p = self.params
        road_input = np.array([0.0, 0.0, -1.0, p.tire_damping / p.unsprung_mass])
        self._gains = preview_gains(self.design, road_input,
                                    np.concatenate([[0.0], offsets[:used]])) if used else np.zeros(0)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        x = np.stack([columns[name] for name in LQR_STATE_NAMES])    # (4, n): the LQR state
        u = -(self._k @ x)                                           # u = -K x
        if self._gains.size:                                         # - sum_j h_j z_r'(t + tau_j)
            road = np.stack([columns["road_velocity"]] + [columns[name] for name in self._preview_names])
            u = u - self._gains @ road
        v = columns["body_vel"] - columns["wheel_vel"]
        return self._realise(self.design.c0 * v + u, v)

    def gains(self) -> dict[str, Any]:
        return {**super().gains(), "preview_time": self.preview_time}
