"""RLlib PPO on the native vector env (run in the RLlib environment, gymnasium 1.2.2)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="needs RLlib: pip install \"ray[rllib]\" \"gymnasium==1.2.2\" (its own venv)")


def test_ppo_trains_on_the_native_vector_env_and_acts_in_range() -> None:
    import gymnasium as gym
    import ray

    from benchmarks.train.rllib_ppo import ENV, build, policy_currents
    from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

    algo = build(num_envs=8, env_runners=0, duration=0.5, batch=800)  # an episode per env per iteration
    try:
        assert isinstance(algo.env_runner.env.unwrapped, MRQuarterCarVectorEnv)  # not a SyncVectorEnv
        sampled = []
        for _ in range(3):
            result = algo.train()
            sampled.append(result["env_runners"]["num_env_steps_sampled_lifetime"])
            assert np.isfinite(result["learners"]["default_policy"]["total_loss"])
        assert sampled[0] > 0 and sampled == sorted(sampled) and sampled[-1] > sampled[0]
        assert np.isfinite(result["env_runners"]["episode_return_mean"])
        env = gym.make_vec(ENV, num_envs=64, vectorization_mode="vector_entry_point", duration=1.0)
        obs, _ = env.reset(seed=0)
        currents = []
        for _ in range(50):
            action = policy_currents(algo, obs)
            currents.append(action)
            obs, *_ = env.step(action.astype(np.float32))
        currents = np.concatenate(currents)
        assert currents.shape[1:] == (1,) and np.isfinite(currents).all()
        assert currents.min() >= 0.0 and currents.max() <= 3.0
    finally:
        algo.stop()
        ray.shutdown()
