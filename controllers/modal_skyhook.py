"""Modal skyhook for the half and full car: sky-dampers on the body's heave, pitch and roll.

The body's modal velocities q' = (z', theta', phi') come from the body velocities measured at
the corners (``body_vel_fl``, ...), z_i' = J_i q' with J_i = [1, -x_i, y_i], by least squares
(exact: the corners move with the rigid body). The sky-dampers ask for the generalised force
Q = -C q' on the body, C = diag(c_heave, c_pitch, c_roll), each c = 2 zeta sqrt(k m) of its
mode (k the struts' stiffness about it: sum k_i, sum k_i x_i^2, sum k_i y_i^2; m the body's
mass or inertia). The struts' damper forces f (body force -f_i at corner i) that give it are
the least-squares allocation f = pinv(J^T) C q' (the minimum-norm solution of J^T f = C q',
exact whenever the struts can give it), and each strut realises its share through the damper's
exact inverse at its own deflection rate, clipped to [0, I_max] (a force the damper cannot
give, of the wrong sign or beyond 3 A, gets the nearest it can).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.params import QuarterCarParams

from .base import check_gain, check_observations
from .per_corner import current_vehicle_task
from .skyhook import DEFAULT_SKYHOOK_C_SKY

__all__ = ["ModalSkyhookController", "DEFAULT_MODAL_ZETA"]

_PAPER = QuarterCarParams()
#: The default damping ratio of every sky-damper: the tuned quarter-car skyhook's, c_sky over
#: 2 sqrt(k_s m_s) of the paper's quarter car (so the default is per-corner skyhook's modal
#: damping on the symmetric car in heave).
DEFAULT_MODAL_ZETA = DEFAULT_SKYHOOK_C_SKY / (2.0 * math.sqrt(_PAPER.spring_stiffness * _PAPER.sprung_mass))


class ModalSkyhookController:
    """Sky-dampers on heave, pitch (and roll on the full car), allocated to the struts.

    ``zeta_heave``, ``zeta_pitch``, ``zeta_roll`` are the sky-dampers' damping ratios (>= 0;
    ``zeta_roll`` only on the full car). Reads ``body_vel`` and ``deflection_rate`` at every
    corner. ``predict`` has the SB3 signature of every controller here: (k,) gives (corners,),
    (n, k) gives (n, corners), float32 currents in [0, I_max]. Stateless.
    """

    def __init__(self, env: Any, *, zeta_heave: float = DEFAULT_MODAL_ZETA, zeta_pitch: float = DEFAULT_MODAL_ZETA,
                 zeta_roll: float | None = None) -> None:
        task = current_vehicle_task(env, "ModalSkyhookController", "SkyhookController")
        vehicle = task.vehicle
        if "roll" not in vehicle.dofs and zeta_roll is not None:
            raise ValueError(f"zeta_roll applies to the full car; this vehicle has {vehicle.dofs}: leave it None")
        zetas = {"heave": check_gain("zeta_heave", zeta_heave), "pitch": check_gain("zeta_pitch", zeta_pitch)}
        if "roll" in vehicle.dofs:
            zetas["roll"] = check_gain("zeta_roll", DEFAULT_MODAL_ZETA if zeta_roll is None else zeta_roll)
        self.zetas = zetas
        self.damper = task.damper
        self.observation_names: tuple[str, ...] = tuple(task.observation_names)
        self.corner_names: tuple[str, ...] = vehicle.corner_names
        missing = [f"{signal}_{suffix}" for signal in ("body_vel", "deflection_rate") for suffix in self.corner_names
                   if f"{signal}_{suffix}" not in self.observation_names]
        if missing:
            raise ValueError(f"ModalSkyhookController reads {missing}, not in the observation "
                             f"{list(self.observation_names)}: add 'body_vel' and 'deflection_rate'")
        self._body_vel = np.array([self.observation_names.index(f"body_vel_{s}") for s in self.corner_names])
        self._rate = np.array([self.observation_names.index(f"deflection_rate_{s}") for s in self.corner_names])
        kinematics = vehicle.kinematics
        stiffness = np.array([c.params.spring_stiffness for c in vehicle.corners])
        inertia = {"heave": vehicle.sprung_mass, "pitch": vehicle.pitch_inertia, "roll": vehicle.roll_inertia}
        modal_stiffness = kinematics.T**2 @ stiffness  # sum k_i, sum k_i x_i^2, sum k_i y_i^2
        self.sky_damping = np.array([2.0 * zetas[dof] * math.sqrt(k * inertia[dof])
                                     for dof, k in zip(vehicle.dofs, modal_stiffness)])  # c [N s/m, N m s/rad]
        self.kinematics = kinematics
        self.allocation = np.linalg.pinv(kinematics.T)  # f = pinv(J^T) Q
        self._estimate = np.linalg.pinv(kinematics)     # q' = pinv(J) z_corner'

    def strut_forces(self, modal_force: NDArray[np.float64]) -> NDArray[np.float64]:
        """The damper forces f (n, corners) [N] with J^T f = ``modal_force`` (n, dofs), least squares."""
        return np.asarray(modal_force, dtype=np.float64) @ self.allocation.T

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """The corners' currents [A] for one observation or a batch (see the class docstring)."""
        obs, single = check_observations(observation, self.observation_names)
        body_vel = obs[:, self._body_vel]                 # z_i' at the corners
        rate = obs[:, self._rate]                         # v_i = z_i' - z_ui'
        modal_vel = body_vel @ self._estimate.T           # q' = pinv(J) z_corner'
        desired = self.strut_forces(modal_vel * self.sky_damping)  # body force -f = -C q' through J^T
        current = self.damper.current_for_force(desired.ravel(), rate.ravel())
        action = np.asarray(current, dtype=np.float32).reshape(rate.shape)
        return (action[0] if single else action), state

    def reset(self) -> None:
        """Stateless: nothing to reset."""

    def gains(self) -> dict[str, Any]:
        return {f"zeta_{dof}": zeta for dof, zeta in self.zetas.items()}

    def __repr__(self) -> str:
        return f"ModalSkyhookController({', '.join(f'{k}={v!r}' for k, v in self.gains().items())})"
