"""MRQuarterCarEnv: Gymnasium and SB3 conventions, the info contract, determinism, bad input."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mr_suspension_env
from mr_suspension_env import ISO8608, LinearDamper, PolynomialMRDamper, QuarterCarParams, Sine, Step
from mr_suspension_env.env import INFO_SIGNALS, NON_FINITE_REWARD, REWARD_TERM_KEYS, MRQuarterCarEnv
from mr_suspension_env.render import FRAME_SHAPE
from mr_suspension_env.simulation import DEFAULT_OBSERVATION, OBSERVABLE_SIGNALS

from env_helpers import rollout


def test_make_without_prior_import_in_a_fresh_interpreter() -> None:
    code = ("import gymnasium as gym; env = gym.make('mr_suspension_env:MRQuarterCar-v0'); "
            "obs, info = env.reset(seed=0); print(type(env.unwrapped).__name__, obs.shape)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "MRQuarterCarEnv (6,)" in result.stdout


def test_registration() -> None:
    spec = gym.spec("MRQuarterCar-v0")
    assert spec.max_episode_steps is None  # no TimeLimit: the env truncates itself at duration
    assert spec.vector_entry_point == "mr_suspension_env.vector_env:MRQuarterCarVectorEnv"
    env = gym.make("MRQuarterCar-v0")
    assert isinstance(env.unwrapped, MRQuarterCarEnv)
    assert env.unwrapped.max_steps == 2000  # 10 s / 5 ms
    assert env.spec.max_episode_steps is None  # no TimeLimit can cut an episode short
    assert not any(w.name == "TimeLimit" for w in env.spec.additional_wrappers)


def test_gymnasium_check_env_with_render() -> None:
    env = MRQuarterCarEnv(render_mode="rgb_array")
    check_env(env)  # includes determinism, fresh arrays and the render check


def test_sb3_check_env() -> None:
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_env_checker.check_env(MRQuarterCarEnv(), warn=True)


def test_render_frame() -> None:
    env = MRQuarterCarEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == FRAME_SHAPE and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 4  # sky, road, body, wheel at least
    assert MRQuarterCarEnv().render() is None  # no render mode: nothing


def test_spaces_and_observation_names() -> None:
    env = MRQuarterCarEnv()
    assert env.action_space == gym.spaces.Box(0.0, 3.0, (1,), np.float32)
    assert env.observation_names == DEFAULT_OBSERVATION
    assert env.observation_space.shape == (len(DEFAULT_OBSERVATION),)
    assert env.observation_space.dtype == np.float32
    k = env.observation_names.index("current")
    assert env.observation_space.low[k] == 0.0 and env.observation_space.high[k] == 3.0


def test_custom_observation_and_its_values() -> None:
    names = ("tire_deflection", "road_height", "body_pos", "wheel_pos", "deflection")
    env = MRQuarterCarEnv(observation=names)
    env.reset(seed=3)
    obs, *_ = env.step(np.array([1.0], np.float32))
    values = dict(zip(env.observation_names, obs.astype(float)))
    assert values["deflection"] == pytest.approx(values["body_pos"] - values["wheel_pos"], abs=1e-6)
    assert values["tire_deflection"] == pytest.approx(values["wheel_pos"] - values["road_height"], abs=1e-6)


@pytest.mark.parametrize("bad", [("nonsense",), ("deflection", "deflection"), (), "deflection"])
def test_bad_observation_raises(bad) -> None:
    with pytest.raises((ValueError, TypeError)):
        MRQuarterCarEnv(observation=bad)


def test_every_observable_signal_can_be_observed() -> None:
    env = MRQuarterCarEnv(observation=OBSERVABLE_SIGNALS)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(OBSERVABLE_SIGNALS),)


def test_info_contract_and_reward_terms_sum_exactly() -> None:
    env = MRQuarterCarEnv()
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(0, 3, 1).astype(np.float32))
        for key in (*INFO_SIGNALS, *REWARD_TERM_KEYS, "time", "action_clipped", "clipped_actions"):
            assert key in info
        assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
        terms = [info[key] for key in REWARD_TERM_KEYS]
        assert reward == terms[0] + terms[1] + terms[2] + terms[3] + terms[4]  # exactly, in this order
        assert all(t <= 0.0 for t in terms)
        values = dict(zip(env.observation_names, obs))
        assert info["body_acc"] == pytest.approx(float(values["body_acc"]), rel=1e-6)
        assert info["current"] == pytest.approx(float(values["current"]), rel=1e-6)


def test_reward_terms_follow_their_definitions_on_a_quasi_static_step() -> None:
    # One physics step per control period, so the period average is the end value.
    weights = {"comfort": 2.0, "road_holding": 3.0, "working_space": 5.0, "effort": 7.0}
    env = MRQuarterCarEnv(sim_dt=0.001, control_dt=0.001, reward_weights=weights)
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.array([1.5], np.float32))
    p = env.params
    assert info["reward_comfort"] == pytest.approx(-2.0 * info["body_acc"] ** 2, rel=1e-12)
    assert info["reward_road_holding"] == pytest.approx(-3.0 * (info["tire_force"] / p.static_load) ** 2, rel=1e-12)
    assert info["reward_working_space"] == pytest.approx(-5.0 * (info["deflection"] / p.stroke) ** 2, rel=1e-12)
    assert info["reward_effort"] == pytest.approx(-7.0 * (1.5 / 3.0) ** 2, rel=1e-12)


@pytest.mark.parametrize("weights, error", [({"comfrot": 1.0}, ValueError), ({"effort": -1.0}, ValueError),
                                            ({"effort": math.nan}, ValueError), ([1, 2], TypeError)])
def test_bad_reward_weights_raise(weights, error) -> None:
    with pytest.raises(error):
        MRQuarterCarEnv(reward_weights=weights)


def test_determinism_same_seed_identical_different_seed_different() -> None:
    actions = np.random.default_rng(5).uniform(0, 3, (300, 1)).astype(np.float32)
    obs_a, rew_a, _ = rollout(MRQuarterCarEnv(), actions, seed=11)
    obs_b, rew_b, _ = rollout(MRQuarterCarEnv(), actions, seed=11)
    obs_c, rew_c, infos_c = rollout(MRQuarterCarEnv(), actions, seed=12)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    assert not np.allclose(obs_a, obs_c)


def test_new_road_realisation_on_every_reset() -> None:
    env = MRQuarterCarEnv(observation=("road_height",))
    env.reset(seed=0)
    first = [env.step(np.array([0.0], np.float32))[0][0] for _ in range(20)]
    env.reset()
    second = [env.step(np.array([0.0], np.float32))[0][0] for _ in range(20)]
    assert not np.allclose(first, second)


def test_truncation_at_duration_and_episode_metrics() -> None:
    # control_dt = sim_dt: the infos are the physics-rate samples the metrics accumulate
    env = MRQuarterCarEnv(duration=1.0, control_dt=0.001)
    _, rewards, infos = rollout(env, np.zeros((2000, 1), np.float32), seed=0)
    assert len(rewards) == 1000  # 1 s at 1 ms
    assert infos[-1]["time"] == pytest.approx(1.0)
    metrics = infos[-1]["episode_metrics"]
    acc = np.array([info["body_acc"] for info in infos])
    assert metrics["body_acc_rms"] == pytest.approx(float(np.sqrt(np.mean(acc ** 2))), rel=1e-12)
    assert metrics["duration"] == pytest.approx(1.0)
    assert "episode_metrics" not in infos[-2]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1, np.float32))


def test_termination_only_on_non_finite_state() -> None:
    # The raw sixth-order damper fit (no linear continuation) on a 1 m step: the deflection
    # rate leaves the fitted range, the force grows like v^6 and the state overflows.
    env = MRQuarterCarEnv(damper=PolynomialMRDamper(extrapolation="polynomial"),
                          road=Step(height=1.0, time=0.01), duration=2.0)
    env.reset(seed=0)
    for _ in range(1000):
        obs, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        if terminated:
            break
    assert terminated and not truncated and info["non_finite_state"] is True
    assert reward == NON_FINITE_REWARD and np.all(np.isfinite(obs))
    assert sum(info[key] for key in (*REWARD_TERM_KEYS, "reward_non_finite")) == reward


def test_fast_current_lag_is_refused() -> None:
    # the lag's eigenvalue -1 / tau is RK4's limit: sim_dt <= 2.785 tau
    with pytest.raises(ValueError, match="stability limit"):
        MRQuarterCarEnv(damper=PolynomialMRDamper(time_constant=1e-4))  # sim_dt 1 ms
    MRQuarterCarEnv(damper=PolynomialMRDamper(time_constant=0.00045))  # 1 ms <= 1.25 ms: fine


def test_task_is_read_only() -> None:
    env = MRQuarterCarEnv()
    with pytest.raises(ValueError):
        env.task.observation_index[0] = 13
    with pytest.raises(ValueError):
        env.task.weights[0] = 0.0
    with pytest.raises(TypeError):
        env.task.reward_weights |= {"comfort": 0.0}


def test_action_at_the_float32_high_is_not_counted_as_clipped() -> None:
    env = MRQuarterCarEnv(damper=PolynomialMRDamper(max_current=2.9))
    env.reset(seed=0)
    *_, info = env.step(np.array([env.action_space.high[0]], np.float32))  # 2.9000000953...
    assert info["action_clipped"] is False and info["current"] == 2.9


def test_action_clipping_is_counted() -> None:
    env = MRQuarterCarEnv()
    env.reset(seed=0)
    *_, info = env.step(np.array([5.0], np.float32))
    assert info["action_clipped"] is True and info["clipped_actions"] == 1 and info["current"] == 3.0
    *_, info = env.step(np.array([-1.0], np.float32))
    assert info["clipped_actions"] == 2 and info["current"] == 0.0
    *_, info = env.step(np.array([1.0], np.float32))
    assert info["action_clipped"] is False and info["clipped_actions"] == 2


@pytest.mark.parametrize(("action", "error"), [(np.array([np.nan], np.float32), ValueError), (np.array([np.inf]), ValueError),
                                             (np.zeros(2), ValueError), (np.zeros((1, 1)), ValueError),
                                             ("one", TypeError), ([None], TypeError)])
def test_bad_actions_raise(action, error) -> None:
    env = MRQuarterCarEnv()
    env.reset(seed=0)
    with pytest.raises(error):
        env.step(action)


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        MRQuarterCarEnv().step(np.zeros(1, np.float32))


def test_unknown_keyword_raises() -> None:
    with pytest.raises(TypeError):
        MRQuarterCarEnv(dampr=LinearDamper(1000.0))
    with pytest.raises(TypeError):
        gym.make("MRQuarterCar-v0", contrl_dt=0.01)
    with pytest.raises(TypeError):
        MRQuarterCarEnv(LinearDamper(1000.0))  # keyword-only


@pytest.mark.parametrize("kwargs, error", [
    ({"control_dt": 0.005, "sim_dt": 0.002}, ValueError),   # not a whole multiple
    ({"duration": 1.0025}, ValueError),                       # not a whole number of periods
    ({"sim_dt": 0.0}, ValueError),
    ({"sim_dt": math.nan}, ValueError),
    ({"road": "iso-Z"}, ValueError),
    ({"road": 3.0}, TypeError),
    ({"params": {"sprung_mass": 300.0}}, TypeError),
    ({"damper": "linear"}, TypeError),
    ({"render_mode": "human"}, ValueError),
])
def test_invalid_arguments_raise(kwargs, error) -> None:
    with pytest.raises(error):
        MRQuarterCarEnv(**kwargs)


def test_reset_options() -> None:
    env = MRQuarterCarEnv(observation=("road_height",))
    obs, _ = env.reset(seed=0, options={"road": Sine(0.01, 1.0)})
    obs, *_ = env.step(np.zeros(1, np.float32))
    assert float(obs[0]) == pytest.approx(0.01 * math.sin(2 * math.pi * 0.005), rel=1e-6)
    with pytest.raises(ValueError, match="option"):
        env.reset(options={"roads": None})


def test_pickle_round_trip_continues_identically() -> None:
    env = MRQuarterCarEnv(road=ISO8608("D", 15.0), damper=PolynomialMRDamper(time_constant=0.012))
    env.reset(seed=4)
    for _ in range(10):
        env.step(np.array([2.0], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        a = env.step(np.array([1.0], np.float32))
        b = clone.step(np.array([1.0], np.float32))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]


def test_params_reach_the_plant() -> None:
    """A heavier body changes the response: the parameters are not ignored."""
    actions = np.ones((100, 1), np.float32)
    light, _, _ = rollout(MRQuarterCarEnv(), actions, seed=0)
    heavy, _, _ = rollout(MRQuarterCarEnv(params=QuarterCarParams(sprung_mass=450.0)), actions, seed=0)
    assert not np.allclose(light, heavy)


def episode_length(env, **reset) -> tuple[int, dict]:
    """Steps until the episode ends, and the last info."""
    env.reset(seed=0, **reset)
    steps = 0
    while True:
        steps += 1
        *_, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        if terminated or truncated:
            return steps, info


def test_duration_is_the_one_episode_length(recwarn) -> None:
    from gymnasium.wrappers import RecordEpisodeStatistics

    env = gym.make("MRQuarterCar-v0", duration=30.0)
    assert env.unwrapped.max_steps == 6000
    steps, info = episode_length(env)
    assert steps == 6000 and info["time"] == pytest.approx(30.0)
    assert info["episode_metrics"]["duration"] == pytest.approx(30.0)  # the env saw the end
    env = RecordEpisodeStatistics(gym.make("MRQuarterCar-v0", duration=30.0, control_dt=0.01))
    steps, info = episode_length(env)
    assert steps == 3000 and info["episode"]["l"] == 3000
    assert episode_length(mr_suspension_env.make(control_dt=0.001, duration=2.0))[0] == 2000
    # a spec round trip (as tools that re-create envs do) keeps the length, or takes a new one
    spec = gym.make("MRQuarterCar-v0", duration=3.0).spec
    assert episode_length(gym.make(spec))[0] == 600
    assert episode_length(gym.make(spec, duration=5.0))[0] == 1000
    assert not [w for w in recwarn if "max_episode_steps" in str(w.message)]


def test_duration_through_monitor() -> None:
    monitor = pytest.importorskip("stable_baselines3.common.monitor")
    env = monitor.Monitor(gym.make("MRQuarterCar-v0", duration=30.0))
    steps, info = episode_length(env)
    assert steps == 6000 and info["episode"]["l"] == 6000
    assert env.get_episode_lengths() == [6000]


def test_render_fps_is_the_control_rate() -> None:
    assert gym.make("MRQuarterCar-v0").metadata["render_fps"] == 200
    assert MRQuarterCarEnv(control_dt=0.01).metadata["render_fps"] == 100


def test_sim_dt_beyond_the_rk4_stability_limit_is_refused() -> None:
    from mr_suspension_env.stability import max_stable_sim_dt
    from mr_suspension_env.dynamics import QuarterCarModel

    limit = max_stable_sim_dt(QuarterCarModel())
    with pytest.raises(ValueError, match="stability limit"):
        MRQuarterCarEnv(sim_dt=0.05, control_dt=0.05)
    with pytest.raises(ValueError, match="stability limit"):
        MRQuarterCarEnv(sim_dt=1.001 * limit, control_dt=1.001 * limit, duration=200 * 1.001 * limit)
    MRQuarterCarEnv(sim_dt=0.999 * limit, control_dt=0.999 * limit, duration=200 * 0.999 * limit)
