"""Observation and action options: road preview, sensor noise, the Wk filter states and the
force action, against independent references (the offline road realisation, the damper's
inverse, the offline Wk metrics)."""

from __future__ import annotations

import numpy as np
import pytest

from mr_suspension_env import MRQuarterCarEnv, MRQuarterCarVectorEnv
from mr_suspension_env.kernel import PREVIEW_ROW
from mr_suspension_env.roads import ISO8608, Sine
from mr_suspension_env.roads import DEFAULT_SAMPLE_INTERVAL

ISO = ISO8608("C", speed=20.0)


def _preview_rows(env: MRQuarterCarEnv) -> np.ndarray:
    """The float64 preview heights of the single env's car (the rows its observation reads)."""
    sim = env._sim
    return sim.cars.signals[PREVIEW_ROW:PREVIEW_ROW + env.task.preview_points, 0].copy()


@pytest.mark.parametrize("road", [ISO, Sine(0.01, 1.3)], ids=["iso-streamed", "sine-tabulated"])
def test_preview_is_the_road_met_later(road) -> None:
    """Point j at step k is the height the car meets preview_offsets[j] later (info road_height
    at that step), to 1e-12; and the offline realisation at t + offset, also past the end."""
    env = MRQuarterCarEnv(road=road, duration=1.0, control_dt=0.001,
                          observation=("deflection", "road_preview", "road_velocity_preview"),
                          preview_time=0.04, preview_points=4)
    assert env.unwrapped.preview_offsets == pytest.approx((0.01, 0.02, 0.03, 0.04), abs=1e-15)
    assert env.observation_names[1:5] == tuple(f"road_preview_{j}" for j in (1, 2, 3, 4))
    obs, info = env.reset(seed=5)
    previews, heights = [_preview_rows(env)], [info["road_height"]]
    observed = [obs]
    for _ in range(env.max_steps):
        obs, _, _, truncated, info = env.step(np.array([1.0], np.float32))
        previews.append(_preview_rows(env))
        heights.append(info["road_height"])
        observed.append(obs)
    previews, heights, observed = np.array(previews), np.array(heights), np.array(observed)
    steps = len(heights)
    for j, lag in enumerate((10, 20, 30, 40)):  # 10 ms apart at 1 ms control
        np.testing.assert_allclose(previews[:steps - lag, j], heights[lag:], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(observed[:, 1:5], previews.astype(np.float32))
    # the offline realisation (for the ISO road: the same seed's draws), also beyond the end
    if road is ISO:
        real = ISO.realise(np.random.default_rng(5), 1.1, sample_interval=DEFAULT_SAMPLE_INTERVAL)
    else:
        real = road
    t = np.arange(steps) * 0.001
    for j, offset in enumerate((0.01, 0.02, 0.03, 0.04)):
        np.testing.assert_allclose(previews[:, j], real.height(t + offset), rtol=0, atol=1e-12)
    velocities = observed[:, 5:9]
    np.testing.assert_allclose(velocities[:, 3], real.velocity(t + 0.04), rtol=1e-6, atol=1e-6)
    assert truncated


def test_preview_between_control_instants_and_vector_equivalence() -> None:
    """Preview points need not be control instants (3 ms apart at 5 ms control); the vector
    env reproduces the single env's preview and noise bit for bit."""
    kwargs = dict(duration=0.5, observation=("body_vel", "road_preview", "deflection"),
                  preview_time=0.012, preview_points=4,
                  observation_noise={"body_vel": 0.01, "road_preview": 0.001})
    single = MRQuarterCarEnv(**kwargs)
    vector = MRQuarterCarVectorEnv(3, **kwargs)
    obs_v, _ = vector.reset(seed=40)
    obs_s, _ = single.reset(seed=41)
    np.testing.assert_array_equal(obs_v[1], obs_s)
    real = ISO.realise(np.random.default_rng(41), 0.6, sample_interval=DEFAULT_SAMPLE_INTERVAL)
    for k in range(1, 50):
        action = np.full((3, 1), 0.5 + 0.02 * k, np.float32)
        obs_v, *_ = vector.step(action)
        obs_s, *_ = single.step(action[1])
        np.testing.assert_array_equal(obs_v[1], obs_s)
        exact = real.height(k * 0.005 + np.array([0.003, 0.006, 0.009, 0.012]))
        np.testing.assert_allclose(_preview_rows(single), exact, rtol=0, atol=1e-12)


def test_observation_noise_statistics_and_the_road_unchanged() -> None:
    """Noisy minus noiseless observations: zero mean, the given std per entry, independent of
    the road (a seed gives the same road with and without noise)."""
    names = ("deflection", "body_acc", "current")
    std = (0.002, 0.0, 0.05)
    clean = MRQuarterCarVectorEnv(64, duration=1.0, observation=names)
    noisy = MRQuarterCarVectorEnv(64, duration=1.0, observation=names, observation_noise=std)
    assert noisy.single_observation_space.high[2] == np.inf  # a noisy current is unbounded
    assert clean.single_observation_space.high[2] == 3.0
    o_clean, _ = clean.reset(seed=3)
    o_noisy, _ = noisy.reset(seed=3)
    errors = [o_noisy - o_clean]
    for _ in range(199):
        action = np.full((64, 1), 1.0, np.float32)
        o_clean, *_, i_clean = clean.step(action)
        o_noisy, *_, i_noisy = noisy.step(action)
        np.testing.assert_array_equal(i_clean["road_height"], i_noisy["road_height"])
        errors.append(o_noisy - o_clean)
    errors = np.concatenate(errors).astype(np.float64)  # 12,800 samples per column
    n = errors.shape[0]
    for q, s in enumerate(std):
        if s == 0.0:
            assert np.all(errors[:, q] == 0.0)
            continue
        # float32 rounding of the observation adds < 1e-6 relative; 5 standard errors
        assert abs(errors[:, q].mean()) < 5 * s / np.sqrt(n)
        # the sample std's relative standard error is sqrt((kurtosis - 1) / (4 n)), kurtosis
        # 2.7 for the sum of four uniforms: 5 standard errors
        assert errors[:, q].std() == pytest.approx(s, rel=5 * np.sqrt(1.7 / (4 * n)))
    lag1 = np.corrcoef(errors[:-64, 0], errors[64:, 0])[0, 1]  # one step apart, same car
    assert abs(lag1) < 5 / np.sqrt(n)


def test_wk_state_and_the_native_wk_reward() -> None:
    """The comfort_wk term is a_w^2 averaged over each period: its episode mean is the streamed
    body_acc_wk_rms^2; the wk_state entries are the filter states the kernel runs."""
    env = MRQuarterCarEnv(duration=2.0, observation=("body_acc", "wk_state"),
                          reward_weights={"comfort": 0.0, "road_holding": 0.0, "working_space": 0.0,
                                          "effort": 0.0, "comfort_wk": 2.0})
    obs, _ = env.reset(seed=9)
    assert env.observation_names[1:] == tuple(f"wk_state_{q}" for q in range(8))
    np.testing.assert_array_equal(obs[1:], 0.0)
    total, rewards = 0.0, 0.0
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.array([2.0], np.float32))
        np.testing.assert_array_equal(obs[1:], env._sim.streams.wk_state[:, 0].astype(np.float32))
        total += info["reward_comfort_wk"]
        rewards += reward
        assert info["reward_comfort"] == 0.0
        done = terminated or truncated
    assert rewards == pytest.approx(total, rel=1e-12)
    a_w = info["episode_metrics"]["body_acc_wk_rms"]
    assert -total / 2.0 / env.max_steps == pytest.approx(a_w**2, rel=1e-10)


def test_force_action_realises_the_damper_inverse() -> None:
    """The force action's current is Damper.current_for_force at the observed deflection
    rate; forces the damper cannot give there, or outside the box, count as clipped."""
    env = MRQuarterCarEnv(duration=0.5, action="force", max_force=3000.0,
                          observation=("deflection_rate", "current"))
    assert env.action_space.low[0] == -3000.0 and env.action_space.high[0] == 3000.0
    twin = MRQuarterCarEnv(duration=0.5, observation=("deflection_rate", "current"))
    obs, _ = env.reset(seed=2)
    twin.reset(seed=2)
    damper = env.unwrapped.damper
    rng = np.random.default_rng(0)
    clipped_count = 0
    for _ in range(80):
        rate = float(env._sim.cars.signals[6, 0])  # deflection_rate, float64
        force = float(np.float32(rng.uniform(-3500.0, 3500.0)))  # as the float32 action
        expected = float(damper.current_for_force(np.clip(force, -3000.0, 3000.0), rate))
        lo, hi = sorted(float(f) for f in damper.force_limits(rate))
        obs, _, _, _, info = env.step(np.array([force], np.float32))
        twin_obs, *_, twin_info = twin.step(np.array([expected], np.float32))
        assert info["current"] == pytest.approx(expected, abs=1e-12)
        np.testing.assert_array_equal(obs, twin_obs)  # the same current: the same car
        outside = not (lo <= force <= hi) or abs(force) > 3000.0
        assert info["action_clipped"] == outside
        clipped_count += outside
    assert info["clipped_actions"] == clipped_count > 0


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(observation=("deflection", "road_preview"), preview_time=-0.1), ValueError, "preview_time"),
    (dict(observation=("deflection", "road_preview"), preview_time=0.0), ValueError, "preview_time"),
    (dict(preview_time=0.5), ValueError, "road_preview"),
    (dict(observation=("road_preview",), preview_points=0), ValueError, "preview_points"),
    (dict(observation=("road_preview",), preview_points=2.0), TypeError, "preview_points"),
    (dict(observation=("road_preview",), preview_time=0.0105, preview_points=3), ValueError, "sim_dt"),
    (dict(observation=("deflection", "body_vel"), observation_noise=(0.1, 0.1, 0.1)), ValueError,
     "one std per observation name"),
    (dict(observation=("deflection",), observation_noise=np.zeros((1, 1))), ValueError, "shape"),
    (dict(observation=("deflection",), observation_noise={"body_acc": 0.1}), ValueError, "not observed"),
    (dict(observation=("deflection",), observation_noise={"deflection": -0.1}), ValueError, ">= 0"),
    (dict(observation=("deflection",), observation_noise=0.1), TypeError, "observation_noise"),
    (dict(observation=("wk_states",)), ValueError, "wk_state"),
    (dict(action="voltage"), ValueError, "action"),
    (dict(max_force=3000.0), ValueError, "force"),
    (dict(action="force", max_force=-1.0), ValueError, "max_force"),
])
def test_bad_options_raise_clearly(kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        MRQuarterCarEnv(**kwargs)


def test_noise_per_entry_and_per_group() -> None:
    """A group's std applies to its entries; one std per entry is accepted as well."""
    env = MRQuarterCarEnv(observation=("deflection", "road_preview"), preview_points=5,
                          observation_noise={"road_preview": 0.01})
    assert env.task.observation_noise == (0.0, 0.01, 0.01, 0.01, 0.01, 0.01)
    stds = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05)
    per_entry = MRQuarterCarEnv(observation=("deflection", "road_preview"), preview_points=5,
                                observation_noise=stds)
    assert per_entry.task.observation_noise == stds


def test_noise_takes_no_draws_and_a_seed_repeats_it() -> None:
    """Over several episodes (resets without a seed, on a road that draws and on one that does
    not) the roads are those of the noiseless env; a reseed repeats the noise, a new episode
    does not."""
    for road in (ISO, Sine(0.01, 1.3)):
        clean = MRQuarterCarEnv(road=road, duration=0.05, observation=("deflection",))
        noisy = MRQuarterCarEnv(road=road, duration=0.05, observation=("deflection",),
                                observation_noise=(0.001,))
        first = []
        for episode in range(3):
            seed = 7 if episode == 0 else None
            o_clean, i_clean = clean.reset(seed=seed)
            o_noisy, i_noisy = noisy.reset(seed=seed)
            errors = [o_noisy - o_clean]
            for _ in range(noisy.max_steps):
                o_clean, *_, i_clean = clean.step(np.array([1.0], np.float32))
                o_noisy, *_, i_noisy = noisy.step(np.array([1.0], np.float32))
                assert i_clean["road_height"] == i_noisy["road_height"]
                errors.append(o_noisy - o_clean)
            first.append(np.concatenate(errors))
        assert not np.array_equal(first[0], first[1]) and not np.array_equal(first[1], first[2])
        o_clean, _ = clean.reset(seed=7)
        o_noisy, _ = noisy.reset(seed=7)
        np.testing.assert_array_equal(o_noisy - o_clean, first[0][:1])


def test_preview_leaves_a_tabulated_random_road_unchanged() -> None:
    """A harmonic ISO road (tabulated at each reset) is the same realisation with or without a
    preview, and the preview is the road met later, past the episode's end too."""
    road = ISO8608("C", speed=20.0, method="harmonic")
    plain = MRQuarterCarEnv(road=road, duration=0.5, control_dt=0.001, observation=("deflection",))
    ahead = MRQuarterCarEnv(road=road, duration=0.5, control_dt=0.001,
                            observation=("deflection", "road_preview"), preview_time=0.02, preview_points=2)
    _, i_plain = plain.reset(seed=3)
    _, i_ahead = ahead.reset(seed=3)
    heights, previews = [i_ahead["road_height"]], [_preview_rows(ahead)]
    for _ in range(plain.max_steps):
        *_, i_plain = plain.step(np.array([0.5], np.float32))
        *_, i_ahead = ahead.step(np.array([0.5], np.float32))
        assert i_plain["road_height"] == i_ahead["road_height"]
        heights.append(i_ahead["road_height"])
        previews.append(_preview_rows(ahead))
    heights, previews = np.array(heights), np.array(previews)
    np.testing.assert_allclose(previews[:-20, 1], heights[20:], rtol=0, atol=1e-12)
    real = road.realise(np.random.default_rng(3), 0.5, sample_interval=DEFAULT_SAMPLE_INTERVAL)
    np.testing.assert_allclose(previews[-1], real.height(0.5 + np.array([0.01, 0.02])), rtol=0, atol=1e-12)


def test_controllers_refuse_an_env_whose_action_is_the_force() -> None:
    from controllers import SkyhookController

    with pytest.raises(ValueError, match="action='current'"):
        SkyhookController(MRQuarterCarEnv(action="force"))
