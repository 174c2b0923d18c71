"""The offline optimal semi-active bound (``mr_suspension_env.optimal``) and the open-loop
policy that replays it: the CasADi model against the env's kernel, the bound against the
classical laws and random perturbations, windows against the full solve, and bad input."""

from __future__ import annotations

import shutil
import sys

import numpy as np
import pytest

pytest.importorskip("casadi", reason='the optimal bound needs CasADi: pip install "mr-suspension-env[optimal]"')

from controllers import GroundhookController, OpenLoopPolicy, PassiveController, SkyhookController  # noqa: E402
from controllers.rollout import policy_currents, replay  # noqa: E402
from mr_suspension_env import Bump, ISO8608, LinearDamper, PolynomialMRDamper, QuarterCarParams  # noqa: E402
from mr_suspension_env.damper import damper_force  # noqa: E402
from mr_suspension_env.env import MRQuarterCarEnv  # noqa: E402
from mr_suspension_env.kernel import T_ACC_SQ, T_ACC_W_SQ, T_TIRE, T_TIRE_SQ  # noqa: E402
from mr_suspension_env.optimal import OBJECTIVES, casadi_model, evaluate_currents, optimal_currents, road_samples_for  # noqa: E402
from mr_suspension_env.simulation import Simulation, SuspensionTask  # noqa: E402

SOLVER_TOL = 1e-7   # relative slack on objectives compared with a solver's optimum
CLASSICAL = {
    "passive 0 A": lambda env: PassiveController(env, current=0.0),
    "passive 1 A": lambda env: PassiveController(env, current=1.0),
    "passive 3 A": lambda env: PassiveController(env, current=3.0),
    "skyhook": SkyhookController,
    "groundhook": GroundhookController,
}
ROADS = {
    "iso-C": (ISO8608("C", speed=20.0), 1.0),
    "iso-D": (ISO8608("D", speed=20.0), 1.0),
    "bump": (Bump(height=0.05, length=0.5, speed=10.0, start_distance=2.0), 1.5),
}


def test_the_casadi_period_is_the_kernel() -> None:
    """From the kernel's own state, road and current, one CasADi control period (5 RK4 steps)
    reaches the kernel's next state to 1e-12, and the sums over the physics steps (z_s''^2,
    a_w^2 through the Wk sections, tire force and its square) are the kernel's totals."""
    task = SuspensionTask(road=ISO8608("D", speed=20.0), duration=0.5)
    model = casadi_model(task)
    road = road_samples_for(task, None, 21)
    width = 2 * task.n_sub + 1
    sim = Simulation(task, 1)
    sim.reset_car(0, np.random.default_rng(21))
    x = np.concatenate([sim.state[:4, 0], np.zeros(8)])
    totals = np.zeros(4)
    currents = np.random.default_rng(1).uniform(0.0, 3.0, task.n_steps)
    for k, current in enumerate(currents):
        rows = slice(2 * task.n_sub * k, 2 * task.n_sub * k + width)
        x_next, sums, _ = model.period(x, current, np.concatenate([road[0, rows], road[1, rows]]))
        sim.command[0] = current
        sim.advance()
        x_next = np.asarray(x_next).ravel()
        np.testing.assert_allclose(x_next[:4], sim.state[:4, 0], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(x_next[4:], sim.streams.wk_state[:, 0], rtol=1e-9, atol=1e-13)
        x = np.concatenate([sim.state[:4, 0], sim.streams.wk_state[:, 0]])  # no drift between them
        totals += np.asarray(sums).ravel()
    load = task.params.static_load
    kernel = sim.streams.totals[:, 0]
    np.testing.assert_allclose(totals, [kernel[T_ACC_SQ], kernel[T_ACC_W_SQ], kernel[T_TIRE] / load,
                                        kernel[T_TIRE_SQ] / load**2], rtol=1e-10)


@pytest.mark.parametrize("damper", [PolynomialMRDamper(), PolynomialMRDamper(extrapolation="polynomial"),
                                    PolynomialMRDamper(v_fit=0.3), LinearDamper(1800.0)],
                         ids=["mr-linear-ext", "mr-polynomial", "mr-v_fit-0.3", "linear"])
def test_the_damper_expression_is_damper_force(damper) -> None:
    """F(v, I) of the model equals the kernel's ``damper_force`` to 1e-12 across |v| <= 2 m/s
    (beyond v_fit the linear continuation) and I in [0, 3] A."""
    model = casadi_model(SuspensionTask(damper=damper, duration=0.01))
    v = np.linspace(-2.0, 2.0, 801)
    for current in (0.0, 0.7, 3.0):
        ours = np.asarray(model.damper_force(v, current)).ravel()
        kernel = np.array([damper_force(float(x), current, damper.table) for x in v])
        np.testing.assert_allclose(ours, kernel, rtol=1e-12, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("objective", list(OBJECTIVES))
@pytest.mark.parametrize("road_name", list(ROADS))
def test_the_bound_beats_every_classical_law_and_replays_exactly(road_name: str, objective: str) -> None:
    """On one realisation the bound's objective is at most every classical law's (their
    currents replayed through the env on the same road); its currents lie in [0, I_max]; and
    playing them open loop through the env gives the optimiser's objective to 1e-6."""
    road, duration = ROADS[road_name]
    task = SuspensionTask(road=road, duration=duration)
    seed = 7
    samples = road_samples_for(task, road, seed)
    classical = {name: policy_currents(task, road, seed, make)[1][objective] ** 2
                 for name, make in CLASSICAL.items()}
    result = optimal_currents(task, samples, objective)
    assert result.success, result.status
    assert result.constraint_violation < 1e-8
    assert np.all((result.currents >= 0.0) & (result.currents <= task.max_current))
    for name, value in classical.items():
        assert result.value <= value * (1.0 + SOLVER_TOL), (name, result.value, value)
    assert result.passive_value == pytest.approx(classical["passive 0 A"], rel=1e-9)
    metrics = replay(task, road, seed, result.currents)
    assert metrics[objective] ** 2 == pytest.approx(result.value, rel=1e-6)
    assert metrics["dlc"] == pytest.approx(result.metrics["dlc"], rel=1e-6)


def test_a_linear_damper_has_nothing_to_optimise() -> None:
    """With LinearDamper the current has no effect: the optimum is the passive cost exactly."""
    road = ISO8608("C", speed=20.0)
    task = SuspensionTask(damper=LinearDamper(1500.0), road=road, duration=1.0)
    result = optimal_currents(task, road_samples_for(task, road, 3))
    assert result.value == pytest.approx(result.passive_value, rel=1e-9)
    assert replay(task, road, 3, result.currents)["body_acc_rms"] ** 2 == pytest.approx(
        result.passive_value, rel=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("objective", list(OBJECTIVES))
def test_no_random_perturbation_improves_the_bound(objective: str) -> None:
    """200 random perturbations of the optimal sequence (sizes 1 mA to 1 A, projected into
    [0, I_max]) never lower the objective beyond the solver's tolerance."""
    road = ISO8608("C", speed=20.0)
    task = SuspensionTask(road=road, duration=0.5)
    samples = road_samples_for(task, road, 11)
    result = optimal_currents(task, samples, objective)
    assert result.success, result.status
    model = casadi_model(task)
    rng = np.random.default_rng(0)
    values = []
    for size in np.repeat([1e-3, 1e-2, 1e-1, 1.0], 50):
        trial = np.clip(result.currents + size * rng.standard_normal(task.n_steps), 0.0, task.max_current)
        values.append(evaluate_currents(task, samples, trial, model=model)[objective] ** 2)
    assert min(values) >= result.value * (1.0 - 1e-8), (min(values), result.value)


@pytest.mark.slow
def test_windows_come_within_one_percent_of_the_full_solve() -> None:
    """1.5 s windows overlapping by 0.75 s (about one body period) on a 3 s road: within
    1 % of the one full solve, and no better than it beyond the solver's tolerance."""
    road = ISO8608("C", speed=20.0)
    task = SuspensionTask(road=road, duration=3.0)
    samples = road_samples_for(task, road, 5)
    full = optimal_currents(task, samples)
    windowed = optimal_currents(task, samples, window=1.5, overlap=0.75)
    assert full.success and windowed.success
    assert windowed.windows == 3 and full.windows == 1
    assert full.value * (1.0 - SOLVER_TOL) <= windowed.value <= full.value * 1.01
    assert windowed.value < full.passive_value
    metrics = replay(task, road, 5, windowed.currents)
    assert metrics["body_acc_rms"] ** 2 == pytest.approx(windowed.value, rel=1e-6)


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("gcc") is None, reason="jit needs a C compiler (gcc)")
def test_the_compiled_model_finds_the_same_optimum(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """jit=True (the model and its derivatives compiled to C) reaches the same currents."""
    monkeypatch.chdir(tmp_path)  # CasADi's jit writes its temporary files here
    road = ISO8608("C", speed=20.0)
    task = SuspensionTask(road=road, duration=0.5)
    samples = road_samples_for(task, road, 4)
    plain = optimal_currents(task, samples)
    compiled = optimal_currents(task, samples, jit=True)
    np.testing.assert_allclose(compiled.currents, plain.currents, rtol=0, atol=1e-9)
    assert compiled.value == pytest.approx(plain.value, rel=1e-12)


@pytest.mark.slow
def test_dlc_and_deflection_limits_hold_in_the_env() -> None:
    """With DLC <= passive 0 A's and |deflection| <= 90 % of the unconstrained optimum's
    peak, the replayed episode meets both limits (to 1e-6) and still beats passive."""
    road = ISO8608("D", speed=20.0)
    task = SuspensionTask(road=road, duration=1.0)
    samples = road_samples_for(task, road, 9)
    passive = evaluate_currents(task, samples, np.zeros(task.n_steps))
    free = optimal_currents(task, samples)
    limit = 0.9 * free.metrics["deflection_max"]
    bound = optimal_currents(task, samples, dlc_limit=passive["dlc"], deflection_limit=limit)
    assert bound.success, bound.status
    metrics = replay(task, road, 9, bound.currents)
    assert metrics["dlc"] <= passive["dlc"] * (1.0 + 1e-6)
    assert metrics["deflection_max"] <= limit * (1.0 + 1e-6)
    assert free.value * (1.0 - SOLVER_TOL) <= bound.value < bound.passive_value


def test_bad_input_raises_clear_errors() -> None:
    task = SuspensionTask(duration=0.1)
    samples = road_samples_for(task, None, 1)
    with pytest.raises(ValueError, match="body_acc_rms.*body_acc_wk_rms"):
        optimal_currents(task, samples, "comfort")
    with pytest.raises(ValueError, match=r"shape \(2, 201\)"):
        optimal_currents(task, samples[:, :-1])
    with pytest.raises(ValueError, match="dlc_limit"):
        optimal_currents(task, samples, dlc_limit=-0.1)
    with pytest.raises(ValueError, match="deflection_limit"):
        optimal_currents(task, samples, deflection_limit=-0.01)
    with pytest.raises(ValueError, match="warm_start"):
        optimal_currents(task, samples, warm_start=np.full(task.n_steps, 4.0))
    with pytest.raises(ValueError, match="window"):
        optimal_currents(task, samples, window=0.0123)
    with pytest.raises(ValueError, match="seed"):
        road_samples_for(task, ISO8608("C", speed=20.0), None)
    for kwargs, what in (({"damper": PolynomialMRDamper(time_constant=0.01)}, "current lag"),
                         ({"params": QuarterCarParams(bump_stops=True)}, "bump stops"),
                         ({"params": QuarterCarParams(tire_lift_off=True)}, "lift-off")):
        with pytest.raises(NotImplementedError, match=what):
            optimal_currents(SuspensionTask(duration=0.1, **kwargs), samples)


def test_without_casadi_the_error_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi now raises ImportError
    with pytest.raises(ImportError, match=r'pip install "mr-suspension-env\[optimal\]"'):
        casadi_model(SuspensionTask(duration=0.1))


def test_the_open_loop_policy_plays_its_sequence() -> None:
    """One current per step, float64 and unrounded; rows of a batch have their own sequence
    and counter; episode_start rewinds; past the end and bad sequences raise."""
    env = MRQuarterCarEnv(duration=0.02)
    obs, _ = env.reset(seed=0)
    policy = OpenLoopPolicy(env, [0.1, 0.2, 0.3])
    assert [float(policy.predict(obs)[0][0]) for _ in range(3)] == [0.1, 0.2, 0.3]
    with pytest.raises(RuntimeError, match="all 3 currents"):
        policy.predict(obs)
    assert float(policy.predict(obs, episode_start=True)[0][0]) == 0.1
    batch = OpenLoopPolicy(env, [[0.0, 1.0], [2.0, 3.0]])
    action, _ = batch.predict(np.stack([obs, obs]))
    assert action.shape == (2, 1) and action.dtype == np.float64
    np.testing.assert_array_equal(action[:, 0], [0.0, 2.0])
    action, _ = batch.predict(np.stack([obs, obs]), episode_start=np.array([True, False]))
    np.testing.assert_array_equal(action[:, 0], [0.0, 3.0])
    with pytest.raises(ValueError, match="2 rows"):
        batch.predict(np.stack([obs, obs, obs]))
    for bad in ([0.0, np.nan], [0.0, 3.5], [-0.1], np.zeros((1, 1, 2)), []):
        with pytest.raises(ValueError):
            OpenLoopPolicy(env, bad)
