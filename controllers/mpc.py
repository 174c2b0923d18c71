"""Model predictive control of the MR damper over the preview window (CasADi, IPOPT)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.optimal import DEFAULT_SOLVER_OPTIONS, WindowProblem, casadi_model, rollout
from mr_suspension_env.roads import FilteredNoiseRoad
from mr_suspension_env.simulation import make_task

from .base import Controller, check_choice, check_gain

__all__ = ["MPCController"]

_PLANT = ("body_pos", "body_vel", "wheel_pos", "wheel_vel")


class MPCController(Controller):
    """Receding-horizon control with the env's own nonlinear model (needs the ``optimal`` extra).

    Every control step, for each car: the current sequence over the next ``horizon`` seconds
    that minimises the objective (``"body_acc_rms"``: mean z_s''^2, or ``"body_acc_wk_rms"``:
    mean a_w^2 with the Wk filter states from the observation) on the env's exact discrete model
    (``mr_suspension_env.optimal.casadi_model``: the RK4 steps, the polynomial damper), from the
    observed state, over the road the preview shows; the first current is applied. The road
    between the preview points is the cubic Hermite interpolant of the previewed heights and
    velocities (exact at the points). Warm-started from the previous step's solution, shifted.

    Reads ``body_pos``, ``body_vel``, ``wheel_pos``, ``wheel_vel``, ``road_height``,
    ``road_velocity``, the preview entries ``road_preview_j`` and ``road_velocity_preview_j``
    reaching at least ``horizon``, and ``wk_state`` for the Wk objective. Sees the road ahead.

    ``solve_seconds`` / ``solves``: wall time spent in the solver and the number of solves, for
    the cost per control step (``seconds_per_step``).
    """

    sees_road_ahead = True

    def __init__(self, env: Any, *, horizon: float | None = None, objective: str = "body_acc_rms",
                 solver_options: Mapping[str, Any] | None = None) -> None:
        super().__init__(env)
        self.objective = check_choice("objective", objective, ("body_acc_rms", "body_acc_wk_rms"))
        offsets = np.asarray(self.preview_offsets, dtype=np.float64)
        if offsets.size == 0:
            raise ValueError("MPCController needs the road ahead: make the env with observation="
                             "(..., 'road_preview', 'road_velocity_preview') and preview_time")
        horizon = float(offsets[-1]) if horizon is None else check_gain("horizon", horizon, positive=True)
        periods = horizon / self.control_dt
        at_point = np.flatnonzero(np.isclose(offsets, horizon, rtol=1e-9, atol=0.0))
        if abs(periods - round(periods)) > 1e-9 * periods or at_point.size == 0:
            raise ValueError(f"horizon ({horizon!r} s) must be a whole number of control periods "
                             f"({self.control_dt!r} s) and one of the env's preview points "
                             f"{[round(float(t), 6) for t in offsets]} s")
        self.horizon = horizon
        self.n_periods = int(round(periods))
        used = int(at_point[0]) + 1
        self._spacing = float(offsets[0])  # the preview points are equally spaced from 0
        heights = [f"road_preview_{j + 1}" for j in range(used)]
        velocities = [f"road_velocity_preview_{j + 1}" for j in range(used)]
        wk = [f"wk_state_{q}" for q in range(8)] if self.objective == "body_acc_wk_rms" else []
        self._heights, self._velocities, self._wk = ["road_height", *heights], ["road_velocity", *velocities], wk
        self._columns = self._find_columns((*_PLANT, *self._heights, *self._velocities, *wk))
        # the nominal task the controller knows: the env's plant, damper and periods
        sim_dt = self.control_dt / _substeps(env)
        task = make_task(params=self.params, damper=self.damper, sim_dt=sim_dt,
                         control_dt=self.control_dt, duration=horizon)
        self._n_sub = task.n_sub
        self._sim_dt = sim_dt
        self._model = casadi_model(task, wk=bool(wk))
        options = {**DEFAULT_SOLVER_OPTIONS, "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4,
                   **(solver_options or {})}
        self._problem = WindowProblem(self._model, self.n_periods, self.objective, None, None, options)
        self._guess: dict[int, NDArray[np.float64]] = {}
        self.solve_seconds = 0.0
        self.solves = 0

    @property
    def seconds_per_step(self) -> float:
        """Mean solver wall time per car and control step [s] (nan before the first)."""
        return self.solve_seconds / self.solves if self.solves else float("nan")

    def _road(self, heights: NDArray[np.float64], velocities: NDArray[np.float64]) -> NDArray[np.float64]:
        """The horizon's road as the model takes it: per period, the heights then the velocities
        at its 2 substeps + 1 half-steps, the cubic Hermite interpolant of the preview
        (``FilteredNoiseRoad``: exact at the points, its velocity the exact derivative)."""
        n, n_sub, h = self.n_periods, self._n_sub, 0.5 * self._sim_dt
        z, v = FilteredNoiseRoad(heights, velocities, self._spacing).sample(0.0, h, 2 * n_sub * n + 1)
        index = 2 * n_sub * np.arange(n)[None, :] + np.arange(2 * n_sub + 1)[:, None]
        return np.vstack([z[index], v[index]])

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        n = columns["body_pos"].size
        assert self._fresh is not None
        out = np.empty(n)
        for row in range(n):
            x0 = np.array([columns[name][row] for name in (*_PLANT, *self._wk)])
            road = self._road(np.array([columns[c][row] for c in self._heights]),
                              np.array([columns[c][row] for c in self._velocities]))
            previous = None if self._fresh[row] else self._guess.get(row)
            guess = (np.zeros(self.n_periods) if previous is None
                     else np.append(previous[1:], previous[-1]))
            states, _, _ = rollout(self._model, x0, guess, road)
            started = time.perf_counter()
            currents, *_ = self._problem.solve(x0, road, np.zeros(3), guess, states, 0.0)
            self.solve_seconds += time.perf_counter() - started
            self.solves += 1
            currents = np.clip(currents, 0.0, self.max_current)
            self._guess[row] = currents
            out[row] = currents[0]
        return out

    def gains(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "objective": self.objective}


def _substeps(env: Any) -> int:
    """RK4 steps per control period of the env (from its task; 5 at the defaults)."""
    base = getattr(env, "unwrapped", env)
    task = getattr(base, "task", None)
    if task is None:
        raise TypeError("MPCController needs the env itself (its task's sim_dt), not a description")
    return int(task.n_sub)
