"""The Gymnasium wrappers that carry the trainers' options to other libraries: the common-road
twin (its reward is a 0 A car's on the same road, whatever the agent does) and the training
road distribution (reproducible per seed, within its classes and speeds)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mr_suspension_env  # noqa: F401  (registers the env)
from mr_suspension_env.env import MRQuarterCarEnv
from mr_suspension_env.roads import ISO8608
from mr_suspension_env.wrappers import CommonRoadTwin, TrainingRoads

from env_helpers import rollout

OPTIONS = {"action": "force", "duration": 0.25, "road": "iso-D-108"}


def run(env: gym.Env, actions: np.ndarray, seeds: list[int | None]) -> tuple[list, list, list]:
    """Observations, rewards and infos over one episode per entry of ``seeds``, concatenated."""
    episodes = [rollout(env, actions, seed) for seed in seeds]
    return ([obs for e in episodes for obs in e[0]], [float(r) for e in episodes for r in e[1]],
            [info for e in episodes for info in e[2]])


def test_the_twin_reward_is_a_zero_amp_car_on_the_same_road_whatever_the_action():
    rng = np.random.default_rng(0)
    n = gym.make("MRQuarterCar-v0", **OPTIONS).unwrapped.max_steps
    first = rng.uniform(-4000.0, 4000.0, size=(n, 1)).astype(np.float32)
    second = rng.uniform(-4000.0, 4000.0, size=(n, 1)).astype(np.float32)
    seeds = [7, None, None]  # a seeded episode, then the env's own draws
    twin_a = run(CommonRoadTwin(gym.make("MRQuarterCar-v0", **OPTIONS)), first, seeds)
    twin_b = run(CommonRoadTwin(gym.make("MRQuarterCar-v0", **OPTIONS)), second, seeds)
    passive = run(gym.make("MRQuarterCar-v0", **{**OPTIONS, "action": "current"}), np.zeros((n, 1), np.float32), seeds)
    plain = run(gym.make("MRQuarterCar-v0", **OPTIONS), first, seeds)

    twin_rewards_a = [info["reward_twin"] for info in twin_a[2]]
    assert twin_rewards_a == [info["reward_twin"] for info in twin_b[2]]
    assert twin_rewards_a == passive[1]
    assert len(set(twin_rewards_a)) > n  # three different episodes, not one repeated
    # the agent's car is the plain env's: same observations, reward minus the twin's
    assert all(np.array_equal(a, b) for a, b in zip(twin_a[0], plain[0], strict=True))
    np.testing.assert_array_equal(twin_a[1], np.array(plain[1]) - np.array(passive[1]))
    assert twin_a[1] != twin_b[1]


def test_the_twin_needs_a_made_env_and_a_current_in_the_damper_range():
    with pytest.raises(ValueError, match="gym.make"):
        CommonRoadTwin(MRQuarterCarEnv())
    with pytest.raises(ValueError, match="current"):
        CommonRoadTwin(gym.make("MRQuarterCar-v0"), current=3.5)
    with pytest.raises(ValueError, match="current"):
        CommonRoadTwin(gym.make("MRQuarterCar-v0"), current=-0.1)


def test_training_roads_are_drawn_from_the_classes_and_speeds_and_repeat_with_the_seed():
    def roads(seed: int) -> list[ISO8608]:
        env = TrainingRoads(gym.make("MRQuarterCar-v0", duration=0.01), classes=("B", "D"), speeds=(12.0, 18.0))
        drawn = []
        for k in range(40):
            env.reset(seed=seed if k == 0 else None)
            drawn.append(env.road)
        return drawn

    drawn = roads(3)
    assert drawn == roads(3) and drawn != roads(4)
    assert {road.road_class for road in drawn} == {"B", "D"}
    speeds = np.array([road.speed for road in drawn])
    assert np.all((speeds >= 12.0) & (speeds <= 18.0)) and np.ptp(speeds) > 3.0


def test_training_roads_drive_the_drawn_road_and_keep_a_road_given_to_reset():
    env = TrainingRoads(gym.make("MRQuarterCar-v0", duration=0.1))
    obs, _ = env.reset(seed=11)
    drawn = env.road
    plain = gym.make("MRQuarterCar-v0", duration=0.1)
    expected, _ = plain.reset(seed=11, options={"road": drawn})
    np.testing.assert_array_equal(obs, expected)
    action = np.array([1.0], np.float32)
    np.testing.assert_array_equal(env.step(action)[0], plain.step(action)[0])
    env.reset(options={"road": "iso-A-36"})
    assert env.road == ISO8608("A", speed=10.0)


@pytest.mark.parametrize("kwargs, match", [({"classes": ("B", "Z")}, "classes"), ({"classes": "BC"}, "classes"),
                                           ({"speeds": (20.0, 10.0)}, "speeds"), ({"speeds": (10.0,)}, "speeds")])
def test_training_roads_refuse_bad_options(kwargs: dict, match: str):
    with pytest.raises(ValueError, match=match):
        TrainingRoads(gym.make("MRQuarterCar-v0"), **kwargs)


def test_sb3_checks_the_wrapped_env_rl_zoo3_builds():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = gym.wrappers.RescaleAction(TrainingRoads(CommonRoadTwin(gym.make("MRQuarterCar-v0", action="force"))),
                                     min_action=np.float32(-1.0), max_action=np.float32(1.0))
    check_env(env, warn=False)
