"""The clipped LQR and the preview LQR of the whole half or full car.

Design (``vehicle_lqr_design``): the vehicle linearised at rest with 0 A
(``mr_suspension_env.vehicles.linear``: the kernel's own model, in coordinates relative to the
road, x = (q~, t, q', z_u')), an ideal force u_c in every strut, and the quarter car's cost at
every corner, summed:

    J = integral of  sum_c  w_a z_c''^2 + w_d d_c^2 + w_t t_c^2 + w_u u_c^2  dt,

z_c'' the body's acceleration at corner c, d_c its strut deflection, t_c its tyre deflection.
On the full car the warp of the struts (FL and RR against FR and RL) moves no body mode, so the
accelerations alone do not weigh every force: it needs ``force`` > 0.

Law: u = -K x, from the measured deflections d and tyre deflections t (q~ = pinv(J)(d + t)),
body velocities at the corners (q' = pinv(J) z_c') and wheel velocities; each strut realises
F_c = c0_c v_c + u_c through the damper's exact inverse, clipped to [0, I_max] (c0_c the damper's
slope at 0 A that the linear model holds).

With preview the feedforward u_ff = -integral G(tau) z_r'(t + tau) dtau of the road known ahead
(``preview_lqr.preview_kernel``) is added. What is known ahead of each wheel: a camera's road
ahead of each front wheel (the env's ``road_velocity_preview``, up to ``preview_time``), and,
for each rear wheel, its front wheel's road over the last L / V (``front_to_rear``: the road the
front wheel measured, remembered by the law, which the rear wheel meets L / V later), with the
camera's beyond it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.vehicles.linear import VehicleLinearModel, linearize_vehicle

from .base import Controller, check_gain, check_observations
from .lqr import DEFAULT_LQR_WEIGHTS, _check_weights, solve_lq
from .per_corner import current_vehicle_task
from .preview_lqr import preview_kernel, trapezoid_weights

__all__ = ["DEFAULT_VEHICLE_LQR_WEIGHTS", "VehicleLQRDesign", "vehicle_lqr_design", "VehicleLQRController", "VehiclePreviewLQRController",
           "VEHICLE_LQR_SIGNALS"]

#: The vehicle LQR's default weights: the quarter car's, with a force weight (needed on the full
#: car, see the module docstring; the same on the half car, so that one set serves both).
DEFAULT_VEHICLE_LQR_WEIGHTS: Mapping[str, float] = MappingProxyType({**DEFAULT_LQR_WEIGHTS, "force": 1.0e-7})

#: The per-corner signals of the vehicle LQR's state.
VEHICLE_LQR_SIGNALS = ("deflection", "tire_deflection", "body_vel", "wheel_vel")


@dataclass(frozen=True)
class VehicleLQRDesign:
    """The LQR of a vehicle's linear model (``model``): cost matrices Q, R, N of
    x^T Q x + u^T R u + 2 x^T N u, the Riccati solution P, the gain K (u = -K x), each strut
    damper's slope c0 at 0 A [N s/m] and the closed loop's eigenvalues."""

    model: VehicleLinearModel
    Q: NDArray[np.float64]
    R: NDArray[np.float64]
    N: NDArray[np.float64]
    P: NDArray[np.float64]
    K: NDArray[np.float64]
    c0: NDArray[np.float64]
    closed_loop_eigenvalues: NDArray[np.complex128]


def vehicle_lqr_design(task: Any, weights: Mapping[str, float] | None = None) -> VehicleLQRDesign:
    """The LQR of the vehicle ``task`` (a VehicleTask) for the per-corner cost of the module
    docstring; ``weights`` as the quarter car's (``DEFAULT_LQR_WEIGHTS`` keys; missing ones take
    ``DEFAULT_VEHICLE_LQR_WEIGHTS``)."""
    w = _vehicle_weights(weights)
    model = linearize_vehicle(task)
    a, b, jac = model.A, model.B, model.kinematics
    dofs, c = model.n_dofs, model.n_corners
    if w["force"] <= 0.0 and (w["body_acc"] <= 0.0 or np.linalg.matrix_rank(jac) < c):
        raise ValueError(f"this vehicle's {c} struts move {dofs} body modes, so the body's accelerations do not "
                         "weigh every strut force: give weights['force'] > 0 (e.g. 1e-8 / N^2)")
    velocity = slice(dofs + c, 2 * dofs + c)
    acc_c, acc_d = jac @ a[velocity], jac @ b[velocity]          # z_c'' = J q'' = C x + D u
    deflection = np.hstack([jac, -np.eye(c), np.zeros((c, dofs + c))])   # d = J q~ - t
    tyre = np.hstack([np.zeros((c, dofs)), np.eye(c), np.zeros((c, dofs + c))])
    q = w["body_acc"] * acc_c.T @ acc_c + w["deflection"] * deflection.T @ deflection + w["tire_deflection"] * tyre.T @ tyre
    r = w["body_acc"] * acc_d.T @ acc_d + w["force"] * np.eye(c)
    n = w["body_acc"] * acc_c.T @ acc_d
    p, k = solve_lq(a, b, q, r, n)
    c0 = np.array([float(task.damper.dforce_dv(0.0, 0.0))] * c)
    return VehicleLQRDesign(model=model, Q=q, R=r, N=n, P=p, K=k, c0=c0,
                            closed_loop_eigenvalues=np.linalg.eigvals(a - b @ k))


def _vehicle_weights(weights: Mapping[str, float] | None) -> dict[str, float]:
    """The given weights, checked, over DEFAULT_VEHICLE_LQR_WEIGHTS."""
    given = {} if weights is None else weights
    checked = _check_weights(given)  # (names and values, as the quarter car's)
    return {**DEFAULT_VEHICLE_LQR_WEIGHTS, **{name: checked[name] for name in given}}


class VehicleLQRController:
    """The clipped LQR of the whole vehicle (see the module docstring).

    ``weights``: the quarter car's LQR weights (``body_acc``, ``deflection``,
    ``tire_deflection``, ``force``), applied at every corner; missing keys take
    ``DEFAULT_VEHICLE_LQR_WEIGHTS``. Reads ``deflection``,
    ``tire_deflection``, ``body_vel`` and ``wheel_vel`` at every corner. ``predict`` has the SB3
    signature of every controller here: (k,) gives (corners,), (n, k) gives (n, corners), float32
    currents in [0, I_max].
    """

    sees_road_ahead = False

    def __init__(self, env: Any, *, weights: Mapping[str, float] | None = None) -> None:
        task = current_vehicle_task(env, type(self).__name__, "ClippedLQRController")
        self.task = task
        self.weights = _vehicle_weights(weights)
        self.design = vehicle_lqr_design(task, self.weights)
        self.damper = task.damper
        self.observation_names: tuple[str, ...] = tuple(task.observation_names)
        self.corner_names: tuple[str, ...] = task.vehicle.corner_names
        self._signal = {name: self._columns_of(name) for name in VEHICLE_LQR_SIGNALS}
        jac = self.design.model.kinematics
        self._fit = np.linalg.pinv(jac)  # q = pinv(J) z_corner

    def _columns_of(self, signal: str, corners: tuple[str, ...] | None = None) -> NDArray[np.intp]:
        names = [f"{signal}_{suffix}" for suffix in (self.corner_names if corners is None else corners)]
        missing = [name for name in names if name not in self.observation_names]
        if missing:
            raise ValueError(f"{type(self).__name__} reads {missing}, not in the observation "
                             f"{list(self.observation_names)}: make the env with observation=(..., {signal!r})")
        return np.array([self.observation_names.index(name) for name in names], dtype=np.intp)

    def _state(self, obs: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The design state x (n, s) and the deflection rates v (n, c)."""
        deflection, tyre = obs[:, self._signal["deflection"]], obs[:, self._signal["tire_deflection"]]
        body_vel, wheel_vel = obs[:, self._signal["body_vel"]], obs[:, self._signal["wheel_vel"]]
        x = np.hstack([(deflection + tyre) @ self._fit.T, tyre, body_vel @ self._fit.T, wheel_vel])
        return x, body_vel - wheel_vel

    def _force(self, obs: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The LQR's ideal strut forces u (n, c) [N] at observations ``obs``, design state ``x``."""
        return -(x @ self.design.K.T)

    def ideal_forces(self, observation: Any, episode_start: Any = None) -> NDArray[np.float64]:
        """The LQR's ideal strut forces u (n, corners) [N] beside the passive c0 v, for a batch of
        observations (n, k): what ``predict`` realises, and one control period of the law's memory."""
        obs, _ = check_observations(observation, self.observation_names)
        self._start(obs.shape[0], episode_start)
        return self._force(obs, self._state(obs)[0])

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """The corners' currents [A] for one observation or a batch (see the class docstring)."""
        obs, single = check_observations(observation, self.observation_names)
        self._start(obs.shape[0], episode_start)
        x, rate = self._state(obs)
        u = self._force(obs, x)
        desired = self.design.c0 * rate + u                          # F_c = c0 v_c + u_c
        current = self.damper.current_for_force(desired.ravel(), rate.ravel())
        action = np.asarray(current, dtype=np.float32).reshape(rate.shape)
        return (action[0] if single else action), state

    def _start(self, n: int, episode_start: Any) -> None:
        """Episode starts (stateless here)."""

    def reset(self) -> None:
        """Start a new episode in every row."""

    def gains(self) -> dict[str, Any]:
        return {"weights": dict(self.weights)}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.gains().items())})"


class VehiclePreviewLQRController(VehicleLQRController):
    """The vehicle's clipped LQR with the road ahead as a known disturbance (module docstring).

    ``preview_time`` [s]: how far of the camera's road ahead of the front wheels to use (default:
    the env's whole ``road_velocity_preview``, or 0 without it). ``front_to_rear``: each rear
    wheel's road over the next L / V from its front wheel's measured road (the law remembers it
    over L / V; the history before an episode's start reads 0). Reads the LQR's signals and
    ``road_velocity`` at every corner, and ``road_velocity_preview`` with a camera. Keeps one
    history per batch row: a batch of another size starts every row afresh, ``episode_start``
    rows and ``reset()`` start theirs.
    """

    sees_road_ahead = True

    def __init__(self, env: Any, *, weights: Mapping[str, float] | None = None,
                 preview_time: float | None = None, front_to_rear: bool = True) -> None:
        super().__init__(env, weights=weights)
        if not isinstance(front_to_rear, (bool, np.bool_)):
            raise TypeError(f"front_to_rear must be a bool, got {front_to_rear!r}")
        task = self.task
        lead = task.lead_corners
        names = [f"road_velocity_preview_{self.corner_names[c]}_1" for c in lead]
        camera_dt = task.preview_stride * task.sim_dt
        farthest = task.preview_count * camera_dt if all(name in self.observation_names for name in names) else 0.0
        horizon = farthest if preview_time is None else check_gain("preview_time", preview_time)
        if horizon > farthest * (1.0 + 1e-12):
            raise ValueError(f"preview_time {horizon!r} s is beyond the env's camera preview ({farthest!r} s): make the "
                             f"env with observation=(..., 'road_velocity_preview') and preview_time >= {horizon!r}")
        if horizon == 0.0 and not front_to_rear:
            raise ValueError("no road ahead to use (preview_time 0 and front_to_rear False): use VehicleLQRController")
        self.preview_time, self.front_to_rear = horizon, bool(front_to_rear)
        points = int(round(horizon / camera_dt)) if horizon else 0
        self._road_now = self._columns_of("road_velocity")
        self._camera = {c: self._columns_of("road_velocity_preview", tuple(f"{self.corner_names[c]}_{j + 1}"
                                                                             for j in range(points))) for c in lead}
        self._history = int(math.ceil(max(task.axle_delays) / task.control_dt)) + 2 if front_to_rear else 0
        self._set_gains([self._known_road(c, camera_dt, points) for c in range(task.n_corners)])
        self._past: NDArray[np.float64] | None = None  # (n, leads, history) the front wheels' road velocity

    def _known_road(self, c: int, camera_dt: float, points: int) -> list[list[tuple[float, tuple[Any, ...]]]]:
        """Corner c's road known ahead, as segments of (offset [s], source) over which the
        feedforward integral runs: source ("obs", column) or ("past", lead corner, lag [periods])."""
        task = self.task
        delay, dt = task.axle_delays[c], task.control_dt
        lead = next(l for l in task.lead_corners if task.vehicle.tracks[l] == task.vehicle.tracks[c])
        now: list[tuple[float, tuple[Any, ...]]] = [(0.0, ("obs", int(self._road_now[c])))]
        if delay == 0.0:  # a front wheel: the camera's road ahead of it
            return [now + [((j + 1) * camera_dt, ("obs", int(self._camera[c][j]))) for j in range(points)]]
        ahead: list[tuple[float, tuple[Any, ...]]] = []
        if self.front_to_rear:  # the front wheel's road k periods ago meets the rear wheel delay - k dt later
            k = 1
            while k * dt < delay * (1.0 - 1e-12):
                ahead.append((k * dt, ("past", lead, delay / dt - k)))
                k += 1
        if self.front_to_rear or points:  # the front wheel's road now, then the camera's
            ahead.append((delay, ("obs", int(self._road_now[lead]))))
            ahead += [(delay + (j + 1) * camera_dt, ("obs", int(self._camera[lead][j]))) for j in range(points)]
        if self.front_to_rear:
            return [now + ahead]
        return [now, ahead] if ahead else [now]

    def _set_gains(self, known: list[list[list[tuple[float, tuple[Any, ...]]]]]) -> None:
        """The feedforward's gains on the observed road entries and on the remembered ones: the
        trapezoid rule on G(tau) = R^-1 B^T exp(A_c^T tau) P E_c over each known segment."""
        design, c_total = self.design, self.task.n_corners
        a_closed = design.model.A - design.model.B @ design.K
        terms_obs: list[tuple[int, NDArray[np.float64]]] = []        # (column, gain (corners,))
        terms_past: list[tuple[int, float, NDArray[np.float64]]] = []  # (lead corner, lag, gain)
        for c, segments in enumerate(known):
            for segment in segments:
                offsets = np.array([tau for tau, _ in segment])
                kernel = preview_kernel(a_closed, design.model.B, design.R, design.P,
                                        design.model.E[:, c:c + 1], offsets)[:, :, 0]
                for (_, source), weight, gain in zip(segment, trapezoid_weights(offsets), kernel):
                    if weight == 0.0:
                        continue
                    if source[0] == "obs":
                        terms_obs.append((source[1], weight * gain))
                    else:
                        terms_past.append((source[1], source[2], weight * gain))
        columns = sorted({column for column, _ in terms_obs})
        self._ff_columns = np.array(columns, dtype=np.intp)
        self._ff_gain = np.zeros((len(columns), c_total))         # u_ff = -obs[:, columns] @ gain
        for column, gain in terms_obs:
            self._ff_gain[columns.index(column)] += gain
        self._lead_corners = tuple(sorted({l for l, _, _ in terms_past}))
        self._lead_columns = np.array([self._road_now[l] for l in self._lead_corners], dtype=np.intp)
        self._past_gain = np.zeros((len(self._lead_corners), self._history, c_total))
        for l, lag, gain in terms_past:  # linear interpolation between whole periods back
            low = int(math.floor(lag))
            frac = lag - low
            self._past_gain[self._lead_corners.index(l), low] += (1.0 - frac) * gain
            if frac:
                self._past_gain[self._lead_corners.index(l), low + 1] += frac * gain

    def _start(self, n: int, episode_start: Any) -> None:
        if self._past is None or self._past.shape[0] != n:
            self._past = np.zeros((n, len(self._lead_corners), self._history))
        if episode_start is not None:  # (the quarter-car laws' check of episode_start)
            self._past[Controller._start_mask(episode_start, n)] = 0.0

    def _force(self, obs: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
        u = super()._force(obs, x)
        u -= obs[:, self._ff_columns] @ self._ff_gain
        if self._lead_corners:
            assert self._past is not None
            self._past[:, :, 1:] = self._past[:, :, :-1].copy()
            self._past[:, :, 0] = obs[:, self._lead_columns]            # the front wheels' road now
            u -= np.einsum("nlh,lhc->nc", self._past, self._past_gain)
        return u

    def reset(self) -> None:
        if self._past is not None:
            self._past[:] = 0.0

    def gains(self) -> dict[str, Any]:
        return {**super().gains(), "preview_time": self.preview_time, "front_to_rear": self.front_to_rear}
