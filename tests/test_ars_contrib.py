"""The sb3-contrib comparison counts env steps alike for both trainers: iterations x candidates
x roads x episode steps, what the project's ARS runs; sb3-contrib's own num_timesteps counts a
VecEnv's steps once per sub-env (overcounting by the number of envs), so it is not used."""

from __future__ import annotations

import pytest

from benchmarks.train.ars.contrib import _steps_per_iteration
from benchmarks.train.ars.search import ARSConfig, train


def test_the_steps_of_an_iteration_are_what_the_project_ars_runs():
    config = ARSConfig(iterations=2, directions=2, top_directions=2, roads_per_iteration=3, episode_duration=0.05,
                       eval_every=0)
    assert train(config).env_steps == 2 * _steps_per_iteration(config) == 2 * (2 * 2) * 3 * 10


def test_sb3_contrib_num_timesteps_overcounts_a_vec_env_by_its_envs():
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import ARS
    from stable_baselines3.common.vec_env import VecNormalize

    from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
    from mr_suspension_env.suites import training_roads

    config = ARSConfig(directions=1, top_directions=1, roads_per_iteration=2, episode_duration=0.05)
    env = VecNormalize(SB3VecEnvAdapter(2, road=training_roads(2), action="force", duration=0.05), norm_reward=False)
    model = ARS("LinearPolicy", env, n_delta=1, n_top=1, n_eval_episodes=2, seed=0, device="cpu")
    model.learn(total_timesteps=1)
    assert model._n_updates == 1
    steps = _steps_per_iteration(config)  # 2 candidates x 2 roads x 10 steps
    assert steps == 40 and model.num_timesteps == env.num_envs * steps
