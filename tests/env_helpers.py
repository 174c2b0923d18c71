"""Helpers shared by the env tests: an episode of given actions, recorded."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def rollout(env: gym.Env, actions: np.ndarray, seed: int | None) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Observations (the reset's first), rewards and infos of one episode of ``actions`` from
    ``env.reset(seed=seed)``, up to its end."""
    obs, _ = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), infos
