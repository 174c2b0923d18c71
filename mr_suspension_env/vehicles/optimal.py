"""The offline optimal semi-active bound of the half and full car: the best current at every
strut for a road known in advance.

As ``mr_suspension_env.optimal`` for the quarter car: one current per strut and control period,
held over it, minimising an episode metric of the env subject to exactly its plant (the rigid
body on the quarter car's strut and tyre at every corner, ``vehicles.kernel``), damper (eq. 3
with its linear continuation) and integrator (RK4 at ``sim_dt``, the road at t, t + dt/2,
t + dt under each wheel), from the env's initial state. Multiple shooting in CasADi, IPOPT, a
local optimum; long roads in windows with overlap. The road and the initial state are read from
the env's own simulation after ``reset(seed=...)`` (``episode_road``), so the rear wheels meet
exactly the front wheels' road and the full car's tracks are the env's.

Objectives (the env's episode metrics, squared): ``a_v`` (the whole-body ISO 2631-1 value at
the seat: Wk on the vertical, We on pitch and roll, with the env's factors) and
``seat_acc_rms`` (the body's unweighted vertical acceleration at the seat: the heave's z_s''
with the seat at the centre of gravity). Constraints: DLC per corner, strut deflection.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..optimal import DEFAULT_SOLVER_OPTIONS, OptimalResult, _casadi, _damper_expression, _jit_options, _whole_periods
from ..validation import check_array, check_positive
from .kernel import N_BODY
from .simulation import VehicleSimulation, VehicleTask

__all__ = ["VEHICLE_OBJECTIVES", "VehicleRoad", "VehicleCasadiModel", "vehicle_casadi_model", "episode_road",
           "evaluate_vehicle_currents", "optimal_vehicle_currents"]

VEHICLE_OBJECTIVES: Mapping[str, str] = MappingProxyType({
    "a_v": "mean of a_v^2 over the physics steps (the env's a_v squared: Wk seat vertical, We pitch and roll)",
    "seat_acc_rms": "mean of the seat's vertical z''^2 over the physics steps (the env's seat_acc_rms squared)",
})
_SUM_ROW = {"a_v": 0, "seat_acc_rms": 1}


@dataclass(frozen=True)
class VehicleRoad:
    """One episode's road as the env meets it: ``windows`` (n_steps, 2 substeps + 1, 2, corners),
    each period's road heights [m] and velocities [m/s] under every wheel at its half-steps, and
    ``state`` the kernel's initial state (rows of ``kernel.BODY_STATES``, then per corner)."""

    windows: NDArray[np.float64]
    state: NDArray[np.float64]


def episode_road(task: VehicleTask, seed: int | None) -> VehicleRoad:
    """The road and the initial state of the episode after ``env.reset(seed=seed)``, from the
    env's own simulation (run once with 0 A)."""
    task = _task(task)
    sim = VehicleSimulation(task, 1)
    sim.reset_cars(np.array([0]), [np.random.default_rng(seed)])
    state = sim.cars.state[:, 0].copy()
    windows = np.empty((task.n_steps, 2 * task.n_sub + 1, 2, task.n_corners))
    for k in range(task.n_steps):
        sim.advance()
        windows[k] = sim.streams.road_window[:, :, :, 0]
    return VehicleRoad(windows, state)


def _task(task: VehicleTask) -> VehicleTask:
    if not isinstance(task, VehicleTask):
        raise TypeError(f"task must be a VehicleTask, got {type(task).__name__}")
    unsupported = []
    if task.damper.time_constant > 0.0:
        unsupported.append(f"current lag (damper time_constant = {task.damper.time_constant!r} s > 0)")
    if any(c.params.bump_stops for c in task.vehicle.corners):
        unsupported.append("bump stops")
    if any(c.params.tire_lift_off for c in task.vehicle.corners):
        unsupported.append("tire lift-off")
    if task.action != "current":
        unsupported.append(f"action={task.action!r} (the bound chooses currents)")
    if unsupported:
        raise NotImplementedError("the vehicle's optimal bound does not model " + ", ".join(unsupported)
                                  + "; use a task without them")
    return task


@dataclass(frozen=True)
class VehicleCasadiModel:
    """The vehicle's discrete model in CasADi. ``period``: (x, currents (corners,), road) ->
    (x at the period's end, sums, deflections (substeps x corners)); x is the body's
    (position, velocity) per degree of freedom, each wheel's (position, velocity), then the seat's
    Wk states (8) and, per rotation, its We states (6); road the period's window (2, 2 substeps
    + 1, corners) flattened; sums: a_v^2, seat z''^2, then per corner the normalised tyre force
    and its square, each summed over the period's physics steps."""

    task: VehicleTask
    period: Any
    n_state: int
    n_corners: int
    kernel_rows: NDArray[np.intp]
    _rollouts: dict[int, Any] = field(default_factory=dict, repr=False, compare=False)

    def rollout(self, n: int) -> Any:
        """``period`` accumulated over n periods (``Function.mapaccum``)."""
        if n not in self._rollouts:
            self._rollouts[n] = self.period.mapaccum(f"rollout_{n}", n)
        return self._rollouts[n]

    def initial_state(self, road: VehicleRoad) -> NDArray[np.float64]:
        """x at the episode's start: the kernel's initial state, filters at rest."""
        return np.concatenate([road.state[self.kernel_rows], np.zeros(self.n_state - self.kernel_rows.size)])

    @staticmethod
    def road_matrix(road: VehicleRoad) -> NDArray[np.float64]:
        """One column per period: its window (2, width, corners) flattened."""
        windows = np.transpose(road.windows, (0, 2, 1, 3))  # (n, 2, width, corners)
        return np.ascontiguousarray(windows.reshape(windows.shape[0], -1).T)


def vehicle_casadi_model(task: VehicleTask, jit: bool = False) -> VehicleCasadiModel:
    """The task's discrete model (``VehicleCasadiModel``), as the kernel computes it; ``jit``
    compiles the period and its derivatives to C (``optimal.casadi_model``'s option)."""
    ca = _casadi()
    task = _task(task)
    vehicle, plant = task.vehicle, task.plant()
    dofs, c = len(vehicle.dofs), task.n_corners
    jac = vehicle.kinematics
    inertia = [vehicle.sprung_mass, vehicle.pitch_inertia, vehicle.roll_inertia][:dofs]
    physics = [m.physics for m in task.models]
    table = task.models[0].table
    static = [corner.params.static_load for corner in vehicle.corners]
    dt, n_sub = task.sim_dt, task.n_sub
    width = 2 * n_sub + 1
    seat = np.array([1.0, -vehicle.seat[0], vehicle.seat[1]])[:dofs]
    rotations = dofs - 1
    n_filter = 8 + 6 * rotations
    n_state = 2 * (dofs + c) + n_filter
    kernel_rows = np.array([r for k in range(dofs) for r in (2 * k, 2 * k + 1)]
                           + [r for i in range(c) for r in (N_BODY + 3 * i, N_BODY + 3 * i + 1)], dtype=np.intp)

    def derivative(x: list[Any], current: Any, heights: list[Any], velocities: list[Any]) -> tuple[list[Any], list[Any]]:
        """(dx/dt of the plant states, the tyre forces) at the road ``heights``/``velocities``."""
        q, qd = x[0:2 * dofs:2], x[1:2 * dofs:2]
        body = [0.0] * dofs
        out: list[Any] = [None] * (2 * (dofs + c))
        tyres = []
        for i in range(c):
            p = physics[i]
            zc = sum(jac[i, k] * q[k] for k in range(dofs))
            vc = sum(jac[i, k] * qd[k] for k in range(dofs))
            zu, vu = x[2 * dofs + 2 * i], x[2 * dofs + 2 * i + 1]
            f_susp = p.spring_stiffness * (zc - zu) + _damper_expression(ca, vc - vu, current[i], table)
            f_tire = p.tire_stiffness * (heights[i] - zu) + p.tire_damping * (velocities[i] - vu)
            tyres.append(f_tire)
            out[2 * dofs + 2 * i] = vu
            out[2 * dofs + 2 * i + 1] = (f_susp + f_tire) * p.inv_unsprung_mass       # eq. (2)
            for k in range(dofs):
                body[k] = body[k] - jac[i, k] * f_susp                                 # J^T (-F)
        for k in range(dofs):
            out[2 * k] = qd[k]
            out[2 * k + 1] = body[k] / inertia[k]
        return out, tyres

    def node(road: Any, j: int) -> tuple[list[Any], list[Any]]:
        return ([road[(0 * width + j) * c + i] for i in range(c)], [road[(1 * width + j) * c + i] for i in range(c)])

    def biquads(sections: NDArray[np.float64], count: int, state: list[Any], offset: int, y: Any) -> Any:
        for k in range(count):  # transposed direct form II, as kernel._biquad
            s1, s2 = state[offset + 2 * k], state[offset + 2 * k + 1]
            out = sections[k, 0] * y + s1
            state[offset + 2 * k] = sections[k, 1] * y - sections[k, 4] * out + s2
            state[offset + 2 * k + 1] = sections[k, 2] * y - sections[k, 5] * out
            y = out
        return y

    start = ca.SX.sym("x", n_state)
    current = ca.SX.sym("current", c)
    road = ca.SX.sym("road", 2 * width * c)
    x = [start[j] for j in range(2 * (dofs + c))]
    filters = [start[2 * (dofs + c) + j] for j in range(n_filter)]
    n_plant = len(x)
    av_sq = seat_sq = 0.0
    loads = [0.0] * c
    loads_sq = [0.0] * c
    deflections = []
    h2 = 0.5 * dt
    factors = plant.comfort_factors
    for sub in range(n_sub):
        j = 2 * sub
        a, _ = derivative(x, current, *node(road, j))
        b, _ = derivative([x[m] + h2 * a[m] for m in range(n_plant)], current, *node(road, j + 1))
        cc, _ = derivative([x[m] + h2 * b[m] for m in range(n_plant)], current, *node(road, j + 1))
        d, _ = derivative([x[m] + dt * cc[m] for m in range(n_plant)], current, *node(road, j + 2))
        x = [x[m] + dt / 6.0 * (a[m] + 2.0 * b[m] + 2.0 * cc[m] + d[m]) for m in range(n_plant)]
        now, tyres = derivative(x, current, *node(road, j + 2))  # the accelerations at the step's end
        acc = [now[2 * k + 1] for k in range(dofs)]
        seat_acc = sum(seat[k] * acc[k] for k in range(dofs))
        a_z = biquads(plant.sections[0], 4, filters, 0, seat_acc)
        total = a_z * a_z
        for r in range(rotations):  # (We's fourth section is 1)
            a_r = factors[1 + r] * biquads(plant.sections[1 + r], 3, filters, 8 + 6 * r, acc[1 + r])
            total = total + a_r * a_r
        av_sq = av_sq + total
        seat_sq = seat_sq + seat_acc * seat_acc
        for i in range(c):
            load = tyres[i] / static[i]
            loads[i] = loads[i] + load
            loads_sq[i] = loads_sq[i] + load * load
            deflections.append(sum(jac[i, k] * x[2 * k] for k in range(dofs)) - x[2 * dofs + 2 * i])
    period = ca.Function("vehicle_period", [start, current, road],
                         [ca.vertcat(*x, *filters), ca.vertcat(av_sq, seat_sq, *[v for i in range(c) for v in (loads[i], loads_sq[i])]),
                          ca.vertcat(*deflections)], ["x", "current", "road"], ["x_next", "sums", "deflections"],
                         {"cse": True, **_jit_options(jit)})
    return VehicleCasadiModel(task, period, n_state, c, kernel_rows)


def _rollout(model: VehicleCasadiModel, x0: NDArray[np.float64], currents: NDArray[np.float64],
             road: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    states, sums, deflections = model.rollout(currents.shape[1])(x0, currents, road)
    return np.asarray(states), np.asarray(sums), np.asarray(deflections)


def _metrics(model: VehicleCasadiModel, sums: NDArray[np.float64], deflections: NDArray[np.float64]) -> dict[str, float]:
    """The env's episode metrics a_v, seat_acc_rms, dlc_<corner> and deflection_max_<corner>."""
    task = model.task
    count = sums.shape[1] * task.n_sub
    totals = sums.sum(axis=1)
    out = {"a_v": math.sqrt(totals[0] / count), "seat_acc_rms": math.sqrt(totals[1] / count)}
    peaks = np.abs(deflections).reshape(task.n_sub, model.n_corners, -1).max(axis=(0, 2))
    for i, suffix in enumerate(task.vehicle.corner_names):
        mean = totals[2 + 2 * i] / count
        out[f"dlc_{suffix}"] = math.sqrt(max(totals[3 + 2 * i] / count - mean * mean, 0.0))
        out[f"deflection_max_{suffix}"] = float(peaks[i])
    return out


def _check_currents(task: VehicleTask, currents: ArrayLike, name: str = "currents") -> NDArray[np.float64]:
    u = check_array(name, currents, shape=(task.n_corners, task.n_steps))
    if np.any(u < 0.0) or np.any(u > task.max_current):
        raise ValueError(f"{name} must lie in [0, {task.max_current}] A, got values in [{u.min()!r}, {u.max()!r}]")
    return np.ascontiguousarray(u, dtype=np.float64)


def evaluate_vehicle_currents(task: VehicleTask, road: VehicleRoad, currents: ArrayLike, *,
                              model: VehicleCasadiModel | None = None) -> dict[str, float]:
    """The env's metrics (a_v, seat_acc_rms [m/s^2], DLC and peak deflection [m] per corner) of
    the currents (corners, n_steps) [A] on ``road``, by the model (without the env)."""
    model = vehicle_casadi_model(task) if model is None else model
    u = _check_currents(model.task, currents)
    _, sums, deflections = _rollout(model, model.initial_state(road), u, model.road_matrix(road))
    return _metrics(model, sums, deflections)


class _WindowProblem:
    """The multiple-shooting NLP over n periods (variables per period: the corners' currents and
    the state at its end; with DLC limits, each corner's mean normalised tyre force so far)."""

    def __init__(self, model: VehicleCasadiModel, n: int, objective: str, dlc_limits: NDArray[np.float64] | None,
                 deflection_limit: float | None, options: Mapping[str, Any]) -> None:
        ca = _casadi()
        task, c, nx = model.task, model.n_corners, model.n_state
        width = 2 * (2 * task.n_sub + 1) * c
        self.n, self.nx, self.c = n, nx, c
        self.dlc = dlc_limits is not None
        w = ca.MX.sym("w", c + nx, n)
        x0 = ca.MX.sym("x0", nx)
        road = ca.MX.sym("road", width, n)
        prior = ca.MX.sym("prior", 2 * c + 1)  # per corner: load sum, square sum; then the count
        ends = w[c:, :]
        starts = ca.horzcat(x0, ends[:, :-1])
        reached, sums, deflections = model.period.map(n)(starts, w[:c, :], road)
        count = n * task.n_sub
        g, lbg, ubg = [ca.vec(reached - ends)], [np.zeros(nx * n)], [np.zeros(nx * n)]
        variables = [ca.vec(w)]
        if deflection_limit is not None:
            g.append(ca.vec(deflections) / deflection_limit)
            lbg.append(-np.ones(task.n_sub * c * n))
            ubg.append(np.ones(task.n_sub * c * n))
        if dlc_limits is not None:
            means = ca.MX.sym("mean", c)
            variables.append(means)
            total = prior[2 * c] + count
            for i in range(c):
                g.append((prior[2 * i] + ca.sum2(sums[2 + 2 * i, :])) / total - means[i])
                g.append(((prior[2 * i + 1] + ca.sum2(sums[3 + 2 * i, :])) / total - means[i] ** 2) / dlc_limits[i] ** 2)
                lbg += [np.zeros(1), np.full(1, -np.inf)]
                ubg += [np.zeros(1), np.ones(1)]
        nlp = {"x": ca.vertcat(*variables), "p": ca.vertcat(x0, ca.vec(road), prior),
               "f": ca.sum2(sums[_SUM_ROW[objective], :]) / count, "g": ca.vertcat(*g)}
        self.solver = ca.nlpsol("optimal_vehicle_currents", "ipopt", nlp, dict(options))
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lbx = np.full((c + nx, n), -np.inf)
        ubx = np.full((c + nx, n), np.inf)
        lbx[:c], ubx[:c] = 0.0, task.max_current
        self.lbx, self.ubx = lbx.ravel(order="F"), ubx.ravel(order="F")
        if self.dlc:
            self.lbx, self.ubx = np.append(self.lbx, np.full(c, -np.inf)), np.append(self.ubx, np.full(c, np.inf))

    def solve(self, x0: NDArray[np.float64], road: NDArray[np.float64], prior: NDArray[np.float64],
              guess: NDArray[np.float64], guess_states: NDArray[np.float64],
              guess_means: NDArray[np.float64]) -> tuple[NDArray[np.float64], str, bool, int, float]:
        start = np.vstack([guess, guess_states]).ravel(order="F")
        if self.dlc:
            start = np.append(start, guess_means)
        sol = self.solver(x0=start, p=np.concatenate([x0, road.ravel(order="F"), prior]),
                          lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        stats = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        violation = float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0), initial=0.0))
        currents = x[:(self.c + self.nx) * self.n].reshape((self.c + self.nx, self.n), order="F")[:self.c]
        return currents, str(stats["return_status"]), bool(stats["success"]), int(stats["iter_count"]), violation


def optimal_vehicle_currents(task: VehicleTask, road: VehicleRoad, objective: str = "a_v", *,
                             dlc_limit: float | Sequence[float] | None = None,
                             deflection_limit: float | None = None, warm_start: ArrayLike | None = None,
                             window: float | None = None, overlap: float | None = None,
                             solver_options: Mapping[str, Any] | None = None,
                             jit: bool = False) -> OptimalResult:
    """The currents (corners, n_steps) minimising ``objective`` on one known road (a local
    optimum; ``episode_road`` gives the env's road of a seed).

    ``dlc_limit``: DLC <= the limit at every corner (one value, or one per corner) over the
    episode (on the running totals in windows); ``deflection_limit`` [m]: |strut deflection| at
    every physics step; ``warm_start`` (corners, n_steps) [A], default I_max / 2; ``window`` and
    ``overlap`` [s] as ``optimal.optimal_currents``; ``solver_options`` over
    ``DEFAULT_SOLVER_OPTIONS``; ``jit`` as ``optimal.optimal_currents``.
    """
    started = time.perf_counter()
    task = _task(task)
    if not isinstance(objective, str) or objective not in VEHICLE_OBJECTIVES:
        raise ValueError(f"objective must be one of {list(VEHICLE_OBJECTIVES)}, got {objective!r}")
    if not isinstance(road, VehicleRoad) or road.windows.shape != (task.n_steps, 2 * task.n_sub + 1, 2, task.n_corners):
        raise ValueError("road must be the VehicleRoad of this task (episode_road(task, seed))")
    c, n = task.n_corners, task.n_steps
    limits = None
    if dlc_limit is not None:
        values = np.broadcast_to(np.asarray(dlc_limit, dtype=np.float64), (c,))
        limits = np.array([check_positive(f"dlc_limit[{i}]", float(v)) for i, v in enumerate(values)])
    if deflection_limit is not None:
        deflection_limit = check_positive("deflection_limit", deflection_limit)
    guess_all = np.full((c, n), 0.5 * task.max_current) if warm_start is None else _check_currents(task, warm_start, "warm_start")
    if window is None:
        if overlap is not None:
            raise ValueError("overlap needs a window")
        size, keep = n, n
    else:
        size = min(_whole_periods(task, "window", window), n)
        lap = size // 2 if overlap is None else _whole_periods(task, "overlap", overlap, zero=True)
        if not 0 <= lap < size:
            raise ValueError(f"overlap ({overlap!r} s) must be shorter than the window ({window!r} s)")
        keep = size - lap
    options = {**DEFAULT_SOLVER_OPTIONS, **(solver_options or {})}
    model = vehicle_casadi_model(task, jit=jit)
    matrix = model.road_matrix(road)
    x = model.initial_state(road)
    problems: dict[int, _WindowProblem] = {}
    currents = np.empty((c, n))
    prior = np.zeros(2 * c + 1)
    leftover = np.empty((c, 0))
    statuses: list[tuple[str, bool]] = []
    iterations, violation, begin = 0, 0.0, 0
    while begin < n:
        length = min(size, n - begin)
        last = begin + length == n
        if length not in problems:
            problems[length] = _WindowProblem(model, length, objective, limits, deflection_limit, options)
        part = matrix[:, begin:begin + length]
        guess = np.hstack([leftover, guess_all[:, begin + leftover.shape[1]:begin + length]])
        states, sums, _ = _rollout(model, x, guess, part)
        means = (prior[0:2 * c:2] + sums[2::2].sum(axis=1)) / (prior[2 * c] + length * task.n_sub)
        solved, status, ok, its, viol = problems[length].solve(x, part, prior, guess, states, means)
        solved = np.clip(solved, 0.0, task.max_current)
        statuses.append((status, ok))
        iterations += its
        violation = max(violation, viol)
        kept = length if last else keep
        currents[:, begin:begin + kept] = solved[:, :kept]
        leftover = solved[:, kept:]
        states, sums, _ = _rollout(model, x, solved[:, :kept], part[:, :kept])
        x = states[:, -1]
        per_corner = sums[2:].sum(axis=1)
        prior += np.concatenate([per_corner, [kept * task.n_sub]])
        begin += kept
    row, count = _SUM_ROW[objective], n * task.n_sub
    x0 = model.initial_state(road)

    def value_of(u: NDArray[np.float64]) -> float:
        return float(_rollout(model, x0, u, matrix)[1][row].sum() / count)

    _, sums, deflections = _rollout(model, x0, currents, matrix)
    failed = [status for status, ok in statuses if not ok]
    return OptimalResult(
        currents=currents, objective=objective, value=float(sums[row].sum() / count),
        passive_value=value_of(np.zeros((c, n))), warm_start_value=value_of(guess_all),
        metrics=_metrics(model, sums, deflections), status=failed[0] if failed else statuses[-1][0],
        success=not failed, iterations=iterations, constraint_violation=violation,
        wall_time=time.perf_counter() - started, windows=len(statuses))
