"""MRQuarterCarVectorEnv: the same physics as the single env, Gymnasium's vector conventions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import mr_suspension_env  # noqa: F401
from mr_suspension_env import ISO8608, PolynomialMRDamper, Sine
from mr_suspension_env.kernel import PARALLEL_THRESHOLD
from mr_suspension_env.env import INFO_SIGNALS, REWARD_TERM_KEYS, MRQuarterCarEnv
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

KWARGS = {"duration": 0.5, "road": ISO8608("C", 20.0), "damper": PolynomialMRDamper(time_constant=0.01)}


def test_make_vec_returns_the_native_vector_env() -> None:
    env = gym.make_vec("MRQuarterCar-v0", num_envs=3)
    assert isinstance(env.unwrapped, MRQuarterCarVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert env.action_space.shape == (3, 1) and env.observation_space.shape == (3, 6)
    assert env.single_action_space == gym.spaces.Box(0.0, 3.0, (1,), np.float32)
    assert env.unwrapped.max_steps == 2000


# 19 cars: the vectorised loops run (8 doubles an iteration) beside their scalar remainder
@pytest.mark.parametrize("num_envs, parallel", [(19, False), (PARALLEL_THRESHOLD + 5, True)])
def test_sub_env_i_reproduces_the_single_env_seeded_s_plus_i(num_envs: int, parallel: bool) -> None:
    seed, steps = 100, 60
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 3.5, (steps, num_envs, 1)).astype(np.float32)  # some clipped
    vec = MRQuarterCarVectorEnv(num_envs, parallel=parallel, **KWARGS)
    vec_obs, _ = vec.reset(seed=seed)
    history = [vec_obs]
    rewards, infos = [], []
    for t in range(steps):
        obs, reward, _, _, info = vec.step(actions[t])
        history.append(obs)
        rewards.append(reward)
        infos.append(info)
    for i in (0, 1, num_envs - 1):
        single = MRQuarterCarEnv(**KWARGS)
        obs, _ = single.reset(seed=seed + i)
        np.testing.assert_array_equal(obs, history[0][i])  # bit for bit, as documented
        for t in range(steps):
            obs, reward, _, _, info = single.step(actions[t, i])
            np.testing.assert_array_equal(obs, history[t + 1][i])
            assert reward == rewards[t][i]
            for key in (*INFO_SIGNALS, *REWARD_TERM_KEYS):
                assert info[key] == infos[t][key][i], key
            assert info["clipped_actions"] == infos[t]["clipped_actions"][i]


def test_sub_envs_get_their_own_roads() -> None:
    vec = MRQuarterCarVectorEnv(4, observation=("road_height",), duration=0.5)
    vec.reset(seed=1)
    obs = np.array([vec.step(np.zeros((4, 1), np.float32))[0][:, 0] for _ in range(30)])
    assert len({tuple(np.round(column, 12)) for column in obs.T}) == 4


def test_one_road_per_sub_env() -> None:
    roads = [Sine(0.01, f) for f in (1.0, 2.0, 5.0)]
    vec = MRQuarterCarVectorEnv(3, road=roads, observation=("road_height",), duration=0.5)
    vec.reset(seed=0)
    obs, *_ = vec.step(np.zeros((3, 1), np.float32))
    expected = [0.01 * np.sin(2 * np.pi * f * 0.005) for f in (1.0, 2.0, 5.0)]
    np.testing.assert_allclose(obs[:, 0], expected, rtol=1e-6)
    with pytest.raises(ValueError, match="entries"):
        MRQuarterCarVectorEnv(2, road=roads)


def _run_to_end(vec: MRQuarterCarVectorEnv, steps: int):
    out = []
    for _ in range(steps):
        out.append(vec.step(np.ones((vec.num_envs, 1), np.float32)))
    return out


def test_next_step_autoreset() -> None:
    vec = MRQuarterCarVectorEnv(2, duration=0.05)  # 10 steps
    vec.reset(seed=0)
    results = _run_to_end(vec, 11)
    obs9, _, term9, trunc9, info9 = results[9]
    assert trunc9.all() and not term9.any()
    assert info9["_episode_metrics"].all()
    assert np.all(np.isfinite(info9["episode_metrics"]["body_acc_rms"]))
    obs10, rew10, term10, trunc10, info10 = results[10]  # the reset step: action ignored
    assert not trunc10.any() and np.all(rew10 == 0.0)
    assert np.all(info10["time"] == 0.0)
    assert not info10["_reward_comfort"].any()
    fresh = MRQuarterCarVectorEnv(2, duration=0.05)
    _, fresh_info = fresh.reset(seed=0)
    # a new road realisation (its starting height differs), not a replay of the first
    assert np.all(info10["road_height"] != fresh_info["road_height"])
    assert np.all(obs10 == 0.0)  # at rest on the new road: every default signal is 0


def test_same_step_autoreset_returns_final_obs() -> None:
    vec = MRQuarterCarVectorEnv(2, duration=0.05, autoreset_mode=AutoresetMode.SAME_STEP)
    assert vec.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    vec.reset(seed=0)
    results = _run_to_end(vec, 10)
    obs, _, _, trunc, info = results[9]
    assert trunc.all() and info["_final_obs"].all()
    assert not np.allclose(info["final_obs"], obs)
    assert np.all(obs[:, vec.observation_names.index("current")] == 0.0)  # already reset
    assert info["final_info"]["_episode_metrics"].all()
    assert "episode_metrics" not in info  # only in final_info, as Gymnasium's SAME_STEP does
    assert info["final_info"]["_body_acc"].tolist() == trunc.tolist()
    obs_next, _, _, trunc_next, info_next = vec.step(np.ones((2, 1), np.float32))
    assert not trunc_next.any() and np.all(info_next["time"] == pytest.approx(0.005))


def test_max_episode_steps_shorter_than_duration() -> None:
    vec = gym.make_vec("MRQuarterCar-v0", num_envs=2, max_episode_steps=5)
    vec.reset(seed=0)
    truncations = [vec.step(np.zeros((2, 1), np.float32))[3].all() for _ in range(5)]
    assert truncations == [False] * 4 + [True]


def test_unseeded_reset_keeps_each_sub_env_generator() -> None:
    vec = MRQuarterCarVectorEnv(3, duration=0.1)
    vec.reset(seed=5)
    _, info = vec.reset()
    for i in range(3):
        single = MRQuarterCarEnv(duration=0.1)
        single.reset(seed=5 + i)
        _, single_info = single.reset()
        assert info["road_height"][i] == single_info["road_height"]


def test_seed_list_and_reproducibility() -> None:
    a = MRQuarterCarVectorEnv(3, duration=0.5)
    b = MRQuarterCarVectorEnv(3, duration=0.5)
    obs_a, _ = a.reset(seed=[5, 6, 7])
    obs_b, _ = b.reset(seed=5)
    np.testing.assert_array_equal(obs_a, obs_b)
    for _ in range(10):
        step_a = a.step(np.ones((3, 1), np.float32))
        step_b = b.step(np.ones((3, 1), np.float32))
        np.testing.assert_array_equal(step_a[0], step_b[0])
    with pytest.raises(ValueError, match="seed"):
        a.reset(seed=[1, 2])


@pytest.mark.parametrize(("action", "error"), [(np.zeros((3, 1)), ValueError), (np.zeros((2,)), ValueError),
                                             (np.full((2, 1), np.nan), ValueError), ("x", TypeError)])
def test_bad_actions_raise(action, error) -> None:
    vec = MRQuarterCarVectorEnv(2)
    vec.reset(seed=0)
    with pytest.raises(error):
        vec.step(action)


def test_clipping_is_counted_per_sub_env() -> None:
    vec = MRQuarterCarVectorEnv(2)
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.array([[4.0], [1.0]], np.float32))
    assert info["action_clipped"].tolist() == [True, False]
    assert info["clipped_actions"].tolist() == [1, 0]
    assert info["current"].tolist() == [3.0, 1.0]


@pytest.mark.parametrize("kwargs, error", [({"num_envs": 0}, ValueError), ({"num_envs": 2, "autoreset_mode": "sometimes"}, ValueError),
                                           ({"num_envs": 2, "max_episode_steps": 0}, ValueError),
                                           ({"num_envs": 2, "dampr": None}, TypeError),
                                           ({"num_envs": 2, "render_mode": "rgb_array"}, ValueError)])
def test_bad_constructor_arguments(kwargs, error) -> None:
    with pytest.raises(error):
        MRQuarterCarVectorEnv(**kwargs)


def test_step_before_reset_and_reset_options_raise() -> None:
    vec = MRQuarterCarVectorEnv(2)
    with pytest.raises(RuntimeError):
        vec.step(np.zeros((2, 1), np.float32))
    with pytest.raises(ValueError, match="options"):
        vec.reset(options={"road": "iso-C"})


def test_infos_are_fresh_arrays() -> None:
    vec = MRQuarterCarVectorEnv(2)
    vec.reset(seed=0)
    first = vec.step(np.ones((2, 1), np.float32))
    kept = {key: value.copy() for key, value in first[4].items() if isinstance(value, np.ndarray)}
    obs_kept = first[0].copy()
    vec.step(np.zeros((2, 1), np.float32))
    for key, value in kept.items():
        np.testing.assert_array_equal(first[4][key], value)
    np.testing.assert_array_equal(first[0], obs_kept)


def test_desynchronised_cars_match_single_cars() -> None:
    """Cars at different periods (one restarted mid-episode) and idle cars advance in one kernel
    call; each must follow exactly what a one-car simulation does with the same road and
    commands (11 cars: the vectorised loops run, not only their scalar remainder)."""
    from mr_suspension_env.simulation import Simulation, SuspensionTask

    task = SuspensionTask(duration=0.5, damper=PolynomialMRDamper(time_constant=0.01))
    n = 11
    batch = Simulation(task, n)
    singles = [Simulation(task, 1) for _ in range(n)]
    for car in range(n):
        batch.reset_car(car, np.random.default_rng(car))
        singles[car].reset_car(0, np.random.default_rng(car))
    commands = np.random.default_rng(9).uniform(0, 3, (60, n))
    for t in range(60):
        if t == 20:  # car 1 starts a new episode: from now on it is 20 periods behind
            batch.reset_car(1, np.random.default_rng(100))
            singles[1].reset_car(0, np.random.default_rng(100))
        active = np.ones(n, dtype=np.bool_)
        active[2::4] = t % 3 != 0  # and cars 2, 6, 10 sit some periods out
        batch.command[:] = commands[t]
        obs, _ = batch.advance(active)
        for car in range(n):
            if not active[car]:
                assert np.all(obs[car] == 0.0) and np.all(batch.returns[:, car] == 0.0)
                continue
            singles[car].command[0] = commands[t, car]
            single_obs, _ = singles[car].advance()
            np.testing.assert_array_equal(obs[car], single_obs[0])
            np.testing.assert_array_equal(batch.signals[:, car], singles[car].signals[:, 0])
            np.testing.assert_array_equal(batch.returns[:, car], singles[car].returns[:, 0])
            assert batch.step_index[car] == singles[car].step_index[0]
        for car in range(n):  # idle periods leave the Wk states and episode totals as they were
            np.testing.assert_array_equal(batch.streams.totals[:, car], singles[car].streams.totals[:, 0])
            np.testing.assert_array_equal(batch.streams.wk_state[:, car],
                                          singles[car].streams.wk_state[:, 0])


def test_tabulated_roads_take_a_column_per_distinct_road_not_per_car() -> None:
    """Streamed cars read no table; cars on equal deterministic roads share one column; a
    random road without a stream has its own: memory grows with the roads, not the cars."""
    from mr_suspension_env.roads import Bump, ISO8608, Sine

    sine, bump = Sine(0.01, 2.0), Bump(height=0.05)
    roads = [ISO8608("C", 20.0)] * 5 + [sine] * 3 + [bump] + [ISO8608("C", 20.0, method="harmonic")]
    vec = MRQuarterCarVectorEnv(len(roads), road=roads, duration=0.5)
    vec.reset(seed=0)
    streams = vec._sim.streams
    assert streams.road_table.shape[2] == 4  # zeros, the sine, the bump, the harmonic car's
    assert len(set(streams.road_column[5:8].tolist())) == 1 and set(streams.road_column[:5]) == {0}
    obs_height = []
    for _ in range(50):
        _, _, _, _, info = vec.step(np.zeros((len(roads), 1), np.float32))
        obs_height.append(info["road_height"].copy())
    t = (np.arange(50) + 1) * vec.control_dt
    for car in (5, 7):  # cars sharing the column meet the sine exactly
        np.testing.assert_allclose(np.array(obs_height)[:, car], sine.height(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.array(obs_height)[:, 8], bump.height(t), rtol=0, atol=1e-15)


def test_step_infos_false_builds_infos_only_on_ending_steps():
    """step_infos=False: the same observations, rewards, flags and final infos; {} on other steps."""
    results = {}
    for mode in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
        for step_infos in (True, False):
            env = MRQuarterCarVectorEnv(3, duration=0.05, autoreset_mode=mode, step_infos=step_infos)
            env.reset(seed=4)
            actions = np.random.default_rng(2).uniform(0, 3, (25, 3, 1)).astype(np.float32)
            results[mode, step_infos] = [env.step(a) for a in actions]
        for full, lean in zip(results[mode, True], results[mode, False]):
            for a, b in zip(full[:4], lean[:4]):
                assert np.array_equal(a, b)
            ended = bool((full[2] | full[3]).any())
            if ended:
                assert set(lean[4]) == set(full[4])
                for key in ("final_obs", "episode_metrics") if mode is AutoresetMode.SAME_STEP else ("body_acc",):
                    if key in full[4]:
                        assert str(lean[4][key]) == str(full[4][key])
            else:
                assert lean[4] == {} and "body_acc" in full[4]
    with pytest.raises(TypeError, match="step_infos"):
        MRQuarterCarVectorEnv(2, step_infos=1)
