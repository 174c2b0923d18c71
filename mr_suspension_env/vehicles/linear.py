"""The vehicle's right-hand side from the kernel, and its linearisation at rest for linear design.

``vehicle_rhs`` evaluates the kernel's own derivative (``kernel._stage``: the one vehicle model)
for given states, currents and roads. ``linearize_vehicle`` differentiates it at rest on a flat
road with 0 A (central differences, as ``QuarterCarModel.linearize`` does for the quarter car)
in the coordinates of linear design, which are relative to the road as the quarter car's LQR
coordinates are:

    x = (q~, t, q', z_u')     q~ = q - pinv(J) z_r   the body's heave, pitch, roll over the road's
                                                      least-squares plane [m, rad]
                              t = z_u - z_r           tyre deflections [m]
                              q', z_u'                body and wheel velocities [m/s, rad/s]

so that x' = A x + B u + E z_r', u [N] an ideal force in each strut with the damper force's
sign (on the body -u_c through J_c^T, on the wheel +u_c) and z_r' [m/s] the road velocity
under each wheel. A road that is not a plane (the full car's warp, (I - J pinv(J)) z_r) is left
out: it is a disturbance of the positions the design does not see. The strut deflection is
d = J q~ - t there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kernel import N_BODY, _stage
from .simulation import VehicleTask

__all__ = ["vehicle_rhs", "VehicleLinearModel", "linearize_vehicle"]


def vehicle_rhs(task: VehicleTask, state: ArrayLike, currents: ArrayLike, road_height: ArrayLike = 0.0,
                road_velocity: ArrayLike = 0.0) -> NDArray[np.float64]:
    """The kernel's state derivative (rows of ``kernel.BODY_STATES`` then ``CORNER_STATES`` per
    corner) of states (rows, n) with the corners' currents (corners, n) [A] held and roads
    (corners, n) [m, m/s]; n may be 1 with 1-d arguments."""
    x = np.asarray(state, dtype=np.float64)
    single = x.ndim == 1
    x = np.array(x.reshape(x.shape[0], -1))
    n, c = x.shape[1], task.n_corners
    command = _per_corner(currents, c, n)
    window = np.stack([_per_corner(road_height, c, n), _per_corner(road_velocity, c, n)])[None]
    plant = task.plant()
    for corner in range(c):
        if plant.corner_physics[corner, 8] == 0.0:  # no lag (1 / tau = 0): the current is the command
            x[N_BODY + 3 * corner + 2] = command[corner]
    out = np.zeros_like(x)
    _stage(plant, x, command, window, 0, out, np.zeros((4, c, n)), 0, n)
    return out[:, 0] if single else out


def _per_corner(value: ArrayLike, c: int, n: int) -> NDArray[np.float64]:
    """(c, n) from a scalar, a (c,) vector or a (c, n) array."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 1:
        array = array[:, None]
    return np.ascontiguousarray(np.broadcast_to(array, (c, n)))


@dataclass(frozen=True)
class VehicleLinearModel:
    """x' = A x + B u + E z_r' of a vehicle at rest, 0 A (see the module docstring).

    Attributes
    ----------
    A, B, E : arrays (s, s), (s, c), (s, c)
        s = 2 (dofs + corners) states, c corners.
    kinematics : array (c, dofs)
        J: row c is [1, -x_c, y_c] over the body's degrees of freedom.
    dofs : tuple of str
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    E: NDArray[np.float64]
    kinematics: NDArray[np.float64]
    dofs: tuple[str, ...]

    @property
    def n_dofs(self) -> int:
        return len(self.dofs)

    @property
    def n_corners(self) -> int:
        return self.kinematics.shape[0]


def _design_rows(dofs: int, c: int) -> NDArray[np.intp]:
    """The kernel's state rows of (q, z_u, q', z_u'), the design's order."""
    return np.array([2 * k for k in range(dofs)] + [N_BODY + 3 * i for i in range(c)]
                    + [2 * k + 1 for k in range(dofs)] + [N_BODY + 3 * i + 1 for i in range(c)], dtype=np.intp)


def linearize_vehicle(task: VehicleTask, rel_step: float = 1e-6) -> VehicleLinearModel:
    """The vehicle linearised at rest on a flat road with 0 A: A and the tyres' part of E by
    central differences of the kernel (``vehicle_rhs``), B and the kinematic part of E from the
    corner kinematics and the masses (they define u and the coordinates)."""
    vehicle = task.vehicle
    dofs, c = len(vehicle.dofs), task.n_corners
    jac = vehicle.kinematics
    rows = _design_rows(dofs, c)
    n_state = rows.size
    rest = np.zeros(N_BODY + 3 * c)  # at rest on a flat road: the static balance is the origin
    h = rel_step
    probes = np.repeat(rest[:, None], 2 * n_state + 2 * c, axis=1)
    heights = np.zeros((c, probes.shape[1]))
    velocities = np.zeros((c, probes.shape[1]))
    for j, row in enumerate(rows):
        probes[row, 2 * j] += h
        probes[row, 2 * j + 1] -= h
    for k in range(c):
        velocities[k, 2 * n_state + 2 * k] = h
        velocities[k, 2 * n_state + 2 * k + 1] = -h
    out = vehicle_rhs(task, probes, 0.0, heights, velocities)[rows]
    columns = (out[:, 0::2] - out[:, 1::2]) / (2.0 * h)
    a = columns[:, :n_state]
    tyre = columns[:, n_state:]  # d(x')/d(z_r') through the tyres' damping (velocity rows)
    inertia = np.array([vehicle.sprung_mass, vehicle.pitch_inertia or 0.0, vehicle.roll_inertia or 0.0])[:dofs]
    unsprung = np.array([corner.params.unsprung_mass for corner in vehicle.corners])
    b = np.zeros((n_state, c))
    b[dofs + c:2 * dofs + c] = -(jac / inertia).T          # q'' = M^-1 J^T (-u)
    b[2 * dofs + c:] = np.diag(1.0 / unsprung)             # z_u'' = u / m_u
    e = tyre.copy()
    e[:dofs] = -np.linalg.pinv(jac)                        # q~' = q' - pinv(J) z_r'
    e[dofs:dofs + c] = -np.eye(c)                          # t' = z_u' - z_r'
    return VehicleLinearModel(A=a, B=b, E=e, kinematics=jac, dofs=vehicle.dofs)
