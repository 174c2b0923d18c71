"""The offline optimal semi-active bound: the best current sequence for a road known in advance.

For one road realisation, known over the whole episode, find the coil currents I_k in
[0, I_max] [A], one per control period and held over it as the env holds its action, that
minimise an episode metric of the env, subject to exactly the env's plant (eqs. 1-2), its
damper model (eq. 3, with the linear continuation beyond +-v_fit) and its integrator (fixed-step
RK4 at ``sim_dt``, the road read at t, t + sim_dt/2 and t + sim_dt), from the env's initial
state (at rest, z_s = z_u = z_r(0)). No policy of the env, which holds one current per control
period too, can do better on that road (up to the optimiser's locality, below): the result
bounds what any controller can reach there.

The problem is transcribed by multiple shooting in CasADi and solved by IPOPT: the state at
every control instant is a decision variable, one control period (``substeps`` RK4 steps, one
``casadi.Function``) is mapped over the periods with ``Function.map``, and continuity
constraints join the periods. It is non-convex (the damper force is a polynomial in the
deflection rate, times the current): IPOPT returns a local optimum, from the warm start given.

Long horizons are solved in windows with overlap (solve a window, keep its first part, start
the next window from the state reached): a heuristic, usually a fraction of a percent above
the full solve when the overlap spans a body period or more.

CasADi is an optional dependency: ``pip install "mr-suspension-env[optimal]"``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .damper import _A_SLOPE_HI, _A_SLOPE_LO, _B_SLOPE_HI, _B_SLOPE_LO, _V_FIT
from .roads import Road, make_road
from .simulation import SuspensionTask, make_task
from .validation import check_array, check_nonnegative, check_positive

__all__ = [
    "OBJECTIVES",
    "SUM_NAMES",
    "OptimalResult",
    "CasadiModel",
    "casadi_model",
    "WindowProblem",
    "rollout",
    "optimal_currents",
    "evaluate_currents",
    "road_samples_for",
    "DEFAULT_SOLVER_OPTIONS",
]

#: The objectives, by name: each is an episode metric of the env, squared (a mean square over
#: the physics steps, end-of-step states) [m^2/s^4].
OBJECTIVES: Mapping[str, str] = MappingProxyType({
    "body_acc_rms": "mean of z_s''^2 over the physics steps (the env's body_acc_rms squared)",
    "body_acc_wk_rms": "mean of a_w^2 over the physics steps, a_w the Wk-weighted z_s'' "
                       "(the env's body_acc_wk_rms squared)",
})

#: IPOPT settings used unless ``solver_options`` overrides them (CasADi ``nlpsol`` options).
DEFAULT_SOLVER_OPTIONS: Mapping[str, Any] = MappingProxyType({
    "ipopt.tol": 1e-9,
    "ipopt.acceptable_tol": 1e-7,
    "ipopt.max_iter": 1000,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
})

INSTALL_HINT = 'pip install "mr-suspension-env[optimal]"'


def _casadi() -> Any:
    """The casadi module, or an ImportError saying how to install it."""
    try:
        import casadi
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("the optimal semi-active bound needs CasADi (IPOPT ships in its "
                          f"wheel): {INSTALL_HINT}") from error
    return casadi


# ----------------------------------------------------------------------------- task and road

def _task(task: SuspensionTask | Mapping[str, Any]) -> SuspensionTask:
    """A SuspensionTask from one, or from env keyword arguments; unsupported options raise."""
    if isinstance(task, Mapping):
        task = make_task(**task)
    if not isinstance(task, SuspensionTask):
        raise TypeError(f"task must be a SuspensionTask or a mapping of env arguments, "
                        f"got {type(task).__name__}")
    unsupported = []
    if task.damper.time_constant > 0.0:
        unsupported.append(f"current lag (damper time_constant = {task.damper.time_constant!r} s > 0)")
    if task.params.bump_stops:
        unsupported.append("bump stops (params.bump_stops=True)")
    if task.params.tire_lift_off:
        unsupported.append("tire lift-off (params.tire_lift_off=True)")
    if unsupported:
        raise NotImplementedError("the optimal bound does not model " + ", ".join(unsupported)
                                  + "; use a task without them")
    return task


def road_samples_for(task: SuspensionTask | Mapping[str, Any], road: Road | str | None = None,
                     seed: int | None = None) -> NDArray[np.float64]:
    """The road the env meets after ``reset(seed=seed)``: heights [m] (row 0) and velocities
    [m/s] (row 1) on the half-step grid t = j sim_dt / 2, j = 0 .. 2 substeps n_steps, shape
    (2, task.n_samples). ``road`` defaults to the task's; a random road needs ``seed``.

    The env draws a random road from ``np.random.default_rng(seed)`` as ``Road.realise`` does
    (the ISO 8608 stream it generates in its kernel is that realisation, to rounding)."""
    task = task if isinstance(task, SuspensionTask) else make_task(**task)
    profile = task.road_for(0) if road is None else make_road(road)
    h = 0.5 * task.sim_dt
    if profile.is_random:
        if seed is None:
            raise ValueError(f"a random road ({profile!r}) needs a seed: the env's reset(seed=...)")
        realisation = profile.realise(np.random.default_rng(seed), task.duration, sample_interval=h)
    else:
        realisation = profile.realise(None, task.duration)
    heights, velocities = realisation.sample(0.0, h, task.n_samples)
    return np.array([heights, velocities])


def _road_matrix(task: SuspensionTask, road_samples: ArrayLike) -> NDArray[np.float64]:
    """Road samples (2, n_samples) as one column per control period: the heights then the
    velocities at its 2 substeps + 1 half-steps (the shared ends repeated)."""
    samples = check_array("road_samples", road_samples, ndim=2)
    if samples.shape != (2, task.n_samples):
        raise ValueError(
            f"road_samples must have shape (2, {task.n_samples}): heights [m] and velocities "
            f"[m/s] at the 2 * substeps * n_steps + 1 = {task.n_samples} half-steps t = j sim_dt / 2 "
            f"of the episode (see road_samples_for), got {samples.shape}")
    width = 2 * task.n_sub + 1
    index = 2 * task.n_sub * np.arange(task.n_steps)[None, :] + np.arange(width)[:, None]
    return np.vstack([samples[0][index], samples[1][index]])


def _initial_state(road: NDArray[np.float64], wk: bool) -> NDArray[np.float64]:
    """At rest on the road's starting height, as the env's reset: (z_s, z_s', z_u, z_u'),
    then with ``wk`` the 8 Wk section states at rest."""
    x0 = np.zeros(12 if wk else 4)
    x0[0] = x0[2] = road[0, 0]
    return x0


# ----------------------------------------------------------------------------- the model

#: Rows of the period's ``sums``.
SUM_NAMES: tuple[str, ...] = ("body_acc_sq", "acc_w_sq", "tire_load", "tire_load_sq")
_SUM_ROW = {"body_acc_rms": 0, "body_acc_wk_rms": 1}


@dataclass(frozen=True)
class CasadiModel:
    """The env's discrete model as CasADi functions (SX inside, SI units).

    Attributes
    ----------
    damper_force : casadi.Function
        (v [m/s], I [A]) -> F [N], eq. (3) continued linearly beyond +-v_fit (``damper_force``).
    rk4_step : casadi.Function
        (x = [z_s, z_s', z_u, z_u'], I, road = [z_r, z_r'] at t, t + dt/2, t + dt) -> x after
        one RK4 step of sim_dt with the current held (``dynamics._rk4_step``).
    period : casadi.Function
        (x, I, road of the period) -> (x at its end, sums, deflections): the control period as
        ``substeps`` RK4 steps. x is the 4 plant states, then with ``wk`` the 8 states of the
        env's Wk sections at sim_dt (transposed direct form II, as the kernel's): a linear
        discrete state-space model driven by z_s''. road holds the heights, then the
        velocities, at the period's 2 substeps + 1 half-steps. sums (``SUM_NAMES``) are over
        its physics steps, end-of-step states: sum z_s''^2 [m^2/s^4] (eq. 1), sum a_w^2 (0
        without ``wk``), sum and sum of squares of the dynamic tire force / static load.
        deflections are z_s - z_u [m] at the end of each physics step.
    n_state : int
        Length of x: 4, or 12 with the Wk states.
    """

    task: SuspensionTask
    damper_force: Any
    rk4_step: Any
    period: Any
    n_state: int
    _rollouts: dict[int, Any] = field(default_factory=dict, repr=False, compare=False)

    def rollout(self, n: int) -> Any:
        """``period`` accumulated over n periods (``Function.mapaccum``): (x0, I (1, n),
        road (., n)) -> (states after each period, sums (4, n), deflections (substeps, n))."""
        if n not in self._rollouts:
            self._rollouts[n] = self.period.mapaccum(f"rollout_{n}", n)
        return self._rollouts[n]


def _damper_expression(ca: Any, v: Any, current: Any, table: NDArray[np.float64]) -> Any:
    """F(v, I) = A(v) + I B(v), eq. (3), in the operation order of ``damper.damper_force``;
    beyond +-v_fit (clamped with fmin/fmax) continued with the edge slopes."""
    t = [float(c) for c in table]
    v_fit = t[_V_FIT]
    if math.isfinite(v_fit):
        edge = ca.fmax(ca.fmin(v, v_fit), -v_fit)
        beyond = v - edge                                   # 0 inside the fitted range
    else:                                                   # the raw polynomial everywhere
        edge, beyond = v, 0.0
    e2 = edge * edge
    e4 = e2 * e2
    a_val = (t[0] + t[1] * edge) + e2 * (t[2] + t[3] * edge) + e4 * ((t[4] + t[5] * edge) + e2 * t[6])
    b_val = (t[7] + t[8] * edge) + e2 * (t[9] + t[10] * edge) + e4 * ((t[11] + t[12] * edge) + e2 * t[13])
    if math.isfinite(v_fit):
        high = v > 0.0
        a_val = a_val + ca.if_else(high, t[_A_SLOPE_HI], t[_A_SLOPE_LO]) * beyond
        b_val = b_val + ca.if_else(high, t[_B_SLOPE_HI], t[_B_SLOPE_LO]) * beyond
    return a_val + current * b_val


def _jit_options(jit: bool) -> dict[str, Any]:
    """Function options: with ``jit``, the period and its derivatives (three levels, as
    IPOPT's Hessian needs) are compiled to C by the system compiler (CasADi's jit)."""
    if not jit:
        return {}
    compiled = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O1"], "verbose": False}}
    options = dict(compiled)
    for _ in range(3):
        options = {**compiled, "der_options": options}
    return options


def casadi_model(task: SuspensionTask | Mapping[str, Any], wk: bool = True,
                 jit: bool = False) -> CasadiModel:
    """The task's discrete model (see ``CasadiModel``); ``wk`` adds the Wk filter states;
    ``jit`` compiles the period function and its derivatives to C (needs a C compiler)."""
    ca = _casadi()
    task = _task(task)
    physics, table = task.model.physics, task.model.table
    inv_ms, inv_mu = physics.inv_sprung_mass, physics.inv_unsprung_mass
    ks, kt, ct = physics.spring_stiffness, physics.tire_stiffness, physics.tire_damping
    inv_static = 1.0 / task.params.static_load
    dt, n_sub = task.sim_dt, task.n_sub

    v_sym, i_sym = ca.SX.sym("v"), ca.SX.sym("current")
    damper = ca.Function("damper_force", [v_sym, i_sym],
                         [_damper_expression(ca, v_sym, i_sym, table)], ["v", "current"], ["force"])

    def forces(zs: Any, vs: Any, zu: Any, vu: Any, current: Any, zr: Any, vr: Any) -> tuple[Any, Any]:
        """(suspension force on the body, downward [N]; dynamic tire force [N]), as ``_forces``."""
        f_susp = ks * (zs - zu) + damper(vs - vu, current)
        return f_susp, kt * (zr - zu) + ct * (vr - vu)

    def derivatives(x: list[Any], current: Any, zr: Any, vr: Any) -> list[Any]:
        f_susp, f_tire = forces(*x, current, zr, vr)
        return [x[1], -f_susp * inv_ms, x[3], (f_susp + f_tire) * inv_mu]   # eqs. (1)-(2)

    x_sym = ca.SX.sym("x", 4)
    road6 = ca.SX.sym("road", 6)
    x = [x_sym[j] for j in range(4)]
    h2 = 0.5 * dt
    a = derivatives(x, i_sym, road6[0], road6[1])
    b = derivatives([x[j] + h2 * a[j] for j in range(4)], i_sym, road6[2], road6[3])
    c = derivatives([x[j] + h2 * b[j] for j in range(4)], i_sym, road6[2], road6[3])
    d = derivatives([x[j] + dt * c[j] for j in range(4)], i_sym, road6[4], road6[5])
    w = dt / 6.0
    x_next = [x[j] + w * (a[j] + 2.0 * b[j] + 2.0 * c[j] + d[j]) for j in range(4)]
    rk4 = ca.Function("rk4_step", [x_sym, i_sym, road6], [ca.vertcat(*x_next)],
                      ["x", "current", "road"], ["x_next"])

    sections = task.plant().wk_sections          # Wk at sim_dt, exactly the env's
    n_state = 12 if wk else 4
    width = 2 * n_sub + 1
    start = ca.SX.sym("x", n_state)
    road = ca.SX.sym("road", 2 * width)
    heights, velocities = road[:width], road[width:]
    plant = start[:4]
    wk_state = [start[4 + j] for j in range(8)] if wk else []
    acc_sq = acc_w_sq = load_sum = load_sq = 0.0
    deflections = []
    for sub in range(n_sub):
        j = 2 * sub
        plant = rk4(plant, i_sym, ca.vertcat(heights[j], velocities[j], heights[j + 1],
                                             velocities[j + 1], heights[j + 2], velocities[j + 2]))
        zs, vs, zu, vu = (plant[k] for k in range(4))
        f_susp, f_tire = forces(zs, vs, zu, vu, i_sym, heights[j + 2], velocities[j + 2])
        body_acc = -f_susp * inv_ms                                            # eq. (1)
        acc_sq = acc_sq + body_acc * body_acc
        if wk:  # the four Wk biquads, as kernel._biquad
            y = body_acc
            for k in range(len(sections)):
                s1, s2 = wk_state[2 * k], wk_state[2 * k + 1]
                out = sections[k, 0] * y + s1
                wk_state[2 * k] = sections[k, 1] * y - sections[k, 4] * out + s2
                wk_state[2 * k + 1] = sections[k, 2] * y - sections[k, 5] * out
                y = out
            acc_w_sq = acc_w_sq + y * y
        load = f_tire * inv_static
        load_sum = load_sum + load
        load_sq = load_sq + load * load
        deflections.append(zs - zu)
    period = ca.Function(
        "period", [start, i_sym, road],
        [ca.vertcat(plant, *wk_state), ca.vertcat(acc_sq, acc_w_sq, load_sum, load_sq),
         ca.vertcat(*deflections)],
        ["x", "current", "road"], ["x_next", "sums", "deflections"], _jit_options(jit))
    return CasadiModel(task, damper, rk4, period, n_state)


# ----------------------------------------------------------------------------- evaluation

def rollout(model: CasadiModel, x0: NDArray[np.float64], currents: NDArray[np.float64],
             road: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(states after each period, sums (4, n), deflections (substeps, n)) of ``currents``."""
    states, sums, deflections = model.rollout(currents.size)(x0, currents[None, :], road)
    return np.asarray(states), np.asarray(sums), np.asarray(deflections)


def _metrics(model: CasadiModel, sums: NDArray[np.float64],
             deflections: NDArray[np.float64]) -> dict[str, float]:
    """The env's episode metrics of a rollout from the initial state (as ``episode.py``)."""
    count = sums.shape[1] * model.task.n_sub
    totals = sums.sum(axis=1)
    mean = totals[2] / count
    out = {"body_acc_rms": math.sqrt(totals[0] / count)}
    if model.n_state == 12:
        out["body_acc_wk_rms"] = math.sqrt(totals[1] / count)
    out["dlc"] = math.sqrt(max(totals[3] / count - mean * mean, 0.0))
    out["deflection_max"] = float(np.abs(deflections).max())
    return out


def evaluate_currents(task: SuspensionTask | Mapping[str, Any], road_samples: ArrayLike,
                      currents: ArrayLike, *, model: CasadiModel | None = None) -> dict[str, float]:
    """The env's metrics body_acc_rms, body_acc_wk_rms [m/s^2], dlc and deflection_max [m] of
    the current sequence (n_steps,) [A] on the road, by the model (without the env)."""
    task = _task(task)
    model = casadi_model(task) if model is None else model
    road = _road_matrix(task, road_samples)
    u = _check_currents(task, currents)
    _, sums, deflections = rollout(model, _initial_state(road, model.n_state == 12), u, road)
    return _metrics(model, sums, deflections)


def _check_currents(task: SuspensionTask, currents: ArrayLike, name: str = "currents") -> NDArray[np.float64]:
    u = check_array(name, currents, shape=(task.n_steps,))
    if np.any(u < 0.0) or np.any(u > task.max_current):
        raise ValueError(f"{name} must lie in [0, {task.max_current}] A, got values in "
                         f"[{u.min()!r}, {u.max()!r}]")
    return np.ascontiguousarray(u, dtype=np.float64)


# ----------------------------------------------------------------------------- the bound

@dataclass(frozen=True)
class OptimalResult:
    """The optimal current sequence and how it was found.

    Attributes
    ----------
    currents : ndarray (n_steps,)
        I_k [A], one per control period, in [0, I_max] (a vehicle's: (corners, n_steps),
        ``vehicles.optimal``).
    objective : str
        The objective's name (``OBJECTIVES``).
    value : float
        The objective of ``currents`` [m^2/s^4] (the metric squared), from a rollout of the
        model from the initial state (what the env scores, to rounding).
    passive_value : float
        The objective of the passive damper at 0 A, for reference [m^2/s^4].
    warm_start_value : float
        The objective of the warm start [m^2/s^4].
    metrics : dict
        body_acc_rms (and for the Wk objective body_acc_wk_rms) [m/s^2], dlc, deflection_max [m]
        of ``currents`` (a vehicle's: a_v, seat_acc_rms, and dlc and deflection_max per corner).
    status : str
        IPOPT's return status (the first unsuccessful window's, if any).
    success : bool
        Whether every window's solve succeeded.
    iterations : int
        IPOPT iterations, summed over the windows.
    constraint_violation : float
        Largest violation of the NLP's constraints at the returned solutions (continuity in
        state units, the limits relative to the limit), over the windows.
    wall_time : float
        Seconds spent, building (and compiling) the problems included.
    windows : int
        Number of windows solved (1: the full horizon at once).
    """

    currents: NDArray[np.float64]
    objective: str
    value: float
    passive_value: float
    warm_start_value: float
    metrics: dict[str, float]
    status: str
    success: bool
    iterations: int
    constraint_violation: float
    wall_time: float
    windows: int

    @property
    def metric(self) -> float:
        """The objective's env metric, sqrt(value) [m/s^2]."""
        return math.sqrt(self.value)


class WindowProblem:
    """The multiple-shooting NLP over n periods, built once and solved from any start.

    Variables of period k: the current I_k and the state x_{k+1} at its end (the start x_0 is
    a parameter); with a DLC limit also the mean m of the normalised tire force over the
    episode so far (an auxiliary variable: it keeps the Hessian sparse). Parameters: x_0, the
    road of the n periods, and the totals before the window (sums of the normalised tire
    force and of its square, and their count), so that the DLC limit holds on the episode so
    far."""

    def __init__(self, model: CasadiModel, n: int, objective: str, dlc_limit: float | None,
                 deflection_limit: float | None, options: Mapping[str, Any]) -> None:
        ca = _casadi()
        task = model.task
        nx = model.n_state
        width = 2 * (2 * task.n_sub + 1)
        self.n, self.nx = n, nx
        self.dlc = dlc_limit is not None
        w = ca.MX.sym("w", 1 + nx, n)
        x0 = ca.MX.sym("x0", nx)
        road = ca.MX.sym("road", width, n)
        prior = ca.MX.sym("prior", 3)   # tire-load sum, square sum, count before the window
        current = w[0, :]
        ends = w[1:, :]
        starts = ca.horzcat(x0, ends[:, :-1])
        reached, sums, deflections = model.period.map(n)(starts, current, road)
        count = n * task.n_sub
        f = ca.sum2(sums[_SUM_ROW[objective], :]) / count
        g = [ca.vec(reached - ends)]
        lbg = [np.zeros(nx * n)]
        ubg = [np.zeros(nx * n)]
        variables = [ca.vec(w)]
        if deflection_limit is not None:
            g.append(ca.vec(deflections) / deflection_limit)
            lbg.append(-np.ones(task.n_sub * n))
            ubg.append(np.ones(task.n_sub * n))
        if self.dlc:
            mean = ca.MX.sym("mean")
            variables.append(mean)
            total = prior[2] + count
            g.append((prior[0] + ca.sum2(sums[2, :])) / total - mean)
            g.append(((prior[1] + ca.sum2(sums[3, :])) / total - mean * mean) / dlc_limit**2)
            lbg += [np.zeros(1), np.full(1, -np.inf)]
            ubg += [np.zeros(1), np.ones(1)]
        nlp = {"x": ca.vertcat(*variables), "p": ca.vertcat(x0, ca.vec(road), prior),
               "f": f, "g": ca.vertcat(*g)}
        self.solver = ca.nlpsol("optimal_currents", "ipopt", nlp, dict(options))
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lbx = np.full((1 + nx, n), -np.inf)
        ubx = np.full((1 + nx, n), np.inf)
        lbx[0], ubx[0] = 0.0, task.max_current
        self.lbx, self.ubx = lbx.ravel(order="F"), ubx.ravel(order="F")
        if self.dlc:
            self.lbx, self.ubx = np.append(self.lbx, -np.inf), np.append(self.ubx, np.inf)

    def solve(self, x0: NDArray[np.float64], road: NDArray[np.float64], prior: NDArray[np.float64],
              guess: NDArray[np.float64], guess_states: NDArray[np.float64],
              guess_mean: float) -> tuple[NDArray[np.float64], str, bool, int, float]:
        """(currents, status, success, iterations, constraint violation) from x0."""
        start = np.vstack([guess[None, :], guess_states]).ravel(order="F")
        if self.dlc:
            start = np.append(start, guess_mean)
        sol = self.solver(x0=start, p=np.concatenate([x0, road.ravel(order="F"), prior]),
                          lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        stats = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        violation = float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0), initial=0.0))
        currents = x[: (1 + self.nx) * self.n].reshape((1 + self.nx, self.n), order="F")[0]
        return (currents, str(stats["return_status"]), bool(stats["success"]),
                int(stats["iter_count"]), violation)


def _whole_periods(task: SuspensionTask, name: str, seconds: float, zero: bool = False) -> int:
    """A span [s] as a whole number of control periods (> 0, or >= 0 with ``zero``)."""
    seconds = check_nonnegative(name, seconds) if zero else check_positive(name, seconds)
    periods = seconds / task.control_dt
    if abs(periods - round(periods)) > 1e-9 * max(1.0, periods) or round(periods) < (0 if zero else 1):
        raise ValueError(f"{name} ({seconds!r} s) must be a whole multiple of control_dt "
                         f"({task.control_dt!r} s)")
    return int(round(periods))


def optimal_currents(task: SuspensionTask | Mapping[str, Any], road_samples: ArrayLike,
                     objective: str = "body_acc_rms", *, dlc_limit: float | None = None,
                     deflection_limit: float | None = None, warm_start: ArrayLike | None = None,
                     window: float | None = None, overlap: float | None = None,
                     solver_options: Mapping[str, Any] | None = None,
                     jit: bool = False) -> OptimalResult:
    """The current sequence minimising ``objective`` on one known road (a local optimum).

    The objective is an env episode metric squared, exactly as the env scores it: the mean over
    the physics steps (sim_dt, end-of-step states) of z_s''^2 ("body_acc_rms") or of a_w^2
    ("body_acc_wk_rms", the env's bilinear Wk sections at sim_dt as a linear discrete
    state-space model inside the problem). The current is held over each control period, as
    in the env, so the optimiser cannot switch between the scored physics-rate samples. The
    problem is non-convex: the result is a local optimum, which depends on the warm start.

    Parameters
    ----------
    task : SuspensionTask or mapping
        The env's task (or its keyword arguments): sim_dt, control_dt, duration, params and
        damper. Current lag, bump stops and tire lift-off raise NotImplementedError.
    road_samples : array (2, task.n_samples)
        Road heights [m] and velocities [m/s] on the half-step grid (``road_samples_for``).
    objective : str
        A key of ``OBJECTIVES``.
    dlc_limit : float, optional
        Hard constraint DLC = std(dynamic tire force) / static load <= dlc_limit over the
        episode (e.g. the passive 0 A value); in windows it is imposed on the running totals.
    deflection_limit : float, optional
        Hard constraint |z_s - z_u| <= deflection_limit [m] at every physics step.
    warm_start : array (n_steps,), optional
        Initial currents [A] (e.g. ``policy_currents`` of a skyhook law); default I_max / 2.
    window, overlap : float, optional
        Solve in windows of ``window`` seconds, each overlapping the next by ``overlap``
        seconds (default window / 2), keeping the first window - overlap seconds of each;
        whole multiples of control_dt. Default: the whole horizon at once. Each window ends
        as if the episode did, so its last part is poor: an overlap of about one body period
        (0.75 s or more) keeps the loss against the full solve well under 1 %.
    solver_options : mapping, optional
        CasADi ``nlpsol`` options over ``DEFAULT_SOLVER_OPTIONS`` (e.g. {"ipopt.max_iter": 50}).
    jit : bool
        Compile the period function and its derivatives to C with the system compiler
        (CasADi's jit, "shell" compiler; temporary files in the working directory): each
        IPOPT iteration about 3 x faster, after 5-10 s of compilation; worth it on long
        horizons and for the Wk objective. The result is the same.
    """
    started = time.perf_counter()
    task = _task(task)
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {list(OBJECTIVES)}, got {objective!r}")
    road = _road_matrix(task, road_samples)
    if dlc_limit is not None:
        dlc_limit = check_positive("dlc_limit", dlc_limit)
    if deflection_limit is not None:
        deflection_limit = check_positive("deflection_limit", deflection_limit)
    n = task.n_steps
    guess_all = (np.full(n, 0.5 * task.max_current) if warm_start is None
                 else _check_currents(task, warm_start, "warm_start"))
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

    model = casadi_model(task, wk=objective == "body_acc_wk_rms", jit=jit)
    x0 = _initial_state(road, model.n_state == 12)
    problems: dict[int, WindowProblem] = {}
    currents = np.empty(n)
    x, prior = x0.copy(), np.zeros(3)
    leftover = np.empty(0)
    statuses: list[tuple[str, bool]] = []
    iterations, violation, start = 0, 0.0, 0
    while start < n:
        length = min(size, n - start)
        last = start + length == n
        if length not in problems:
            problems[length] = WindowProblem(model, length, objective, dlc_limit,
                                              deflection_limit, options)
        part = road[:, start:start + length]
        guess = np.concatenate([leftover, guess_all[start + leftover.size:start + length]])
        states, sums, _ = rollout(model, x, guess, part)
        guess_mean = (prior[0] + sums[2].sum()) / (prior[2] + length * task.n_sub)
        solved, status, ok, its, viol = problems[length].solve(x, part, prior, guess, states,
                                                               guess_mean)
        solved = np.clip(solved, 0.0, task.max_current)
        statuses.append((status, ok))
        iterations += its
        violation = max(violation, viol)
        kept = length if last else keep
        currents[start:start + kept] = solved[:kept]
        leftover = solved[kept:]
        states, sums, _ = rollout(model, x, solved[:kept], part[:, :kept])
        x = states[:, -1]
        prior += np.array([sums[2].sum(), sums[3].sum(), kept * task.n_sub])
        start += kept

    scorer = model if model.n_state == 12 else casadi_model(task)   # every metric, Wk included
    start_state = _initial_state(road, True)
    row, count = _SUM_ROW[objective], n * task.n_sub

    def value_of(u: NDArray[np.float64]) -> float:
        return float(rollout(scorer, start_state, u, road)[1][row].sum() / count)

    _, sums, deflections = rollout(scorer, start_state, currents, road)
    failed = [status for status, ok in statuses if not ok]
    return OptimalResult(
        currents=currents, objective=objective, value=float(sums[row].sum() / count),
        passive_value=value_of(np.zeros(n)), warm_start_value=value_of(guess_all),
        metrics=_metrics(scorer, sums, deflections), status=failed[0] if failed else statuses[-1][0],
        success=not failed, iterations=iterations, constraint_violation=violation,
        wall_time=time.perf_counter() - started, windows=len(statuses))
