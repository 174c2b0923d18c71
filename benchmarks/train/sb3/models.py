"""The training envs, the SB3 models of a :class:`~benchmarks.train.sb3.config.TrainingConfig`, and
the throughput check against SB3 on Pendulum-v1.

Training env: ``VecNormalize(VecMonitor([VecRewardScale]([VecWkComfort](SB3VecEnvAdapter))))``,
one native vector env of ``num_envs`` cars on :func:`~mr_suspension_env.suites.training_roads`,
built with the config's ``env_kwargs``. The held-out evaluation env is the same on its own
seeds (the seed plan), with frozen statistics and raw rewards.

Reproducibility: :func:`make_deterministic` selects torch's deterministic kernels and a fixed
number of CPU threads; the model's seed (the seed plan's training seed) seeds torch, NumPy, the
action space and the training env's roads, so a rerun with the same config gives the same weights.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
from benchmarks.train.sb3.config import TrainingConfig
from benchmarks.train.sb3.wrappers import VecRewardScale, VecWkComfort

__all__ = ["ALGORITHM_CLASSES", "make_train_env", "make_eval_env", "new_model", "make_deterministic",
           "sb3_throughput", "pendulum_env"]

ALGORITHM_CLASSES: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}


def _monitored(config: TrainingConfig, num_envs: int) -> VecEnv:
    try:
        venv: VecEnv = SB3VecEnvAdapter(num_envs, **dict(config.env_kwargs))
    except (TypeError, ValueError) as error:
        raise SystemExit(f"mr-train-agent: the env does not take these env options ({error}); fix "
                         f"--env-kwargs or the env flags (env options: {dict(config.env_kwargs)})") from error
    if config.wk_shaping:
        venv = VecWkComfort(venv)
    if config.reward_scale is not None:
        venv = VecRewardScale(venv, config.reward_scale)
    return VecMonitor(venv)


def make_train_env(config: TrainingConfig) -> VecNormalize:
    """The training env (module docstring), observations and rewards normalised."""
    return VecNormalize(_monitored(config, config.num_envs), norm_obs=True, norm_reward=True, gamma=config.gamma)


def make_eval_env(config: TrainingConfig) -> VecNormalize:
    """The held-out evaluation env (``training=False``, raw rewards); SB3's ``EvalCallback`` syncs
    its observation statistics from the training env before each evaluation."""
    return VecNormalize(_monitored(config, config.eval_envs), training=False, norm_obs=True,
                        norm_reward=False, gamma=config.gamma)


def make_deterministic(threads: int = 1) -> None:
    """Deterministic torch kernels on ``threads`` CPU threads (reruns give the same weights)."""
    import torch

    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(max(1, int(threads)))


def new_model(config: TrainingConfig, env: GymEnv, *, tensorboard: str | None = None, verbose: int = 0,
              seed: int | None = None) -> BaseAlgorithm:
    """A new SB3 model of ``config.algo`` with the config's hyperparameters on ``env`` (CPU),
    seeded with ``seed`` (default: the seed plan's first training seed of the run)."""
    hp = dict(config.hyperparameters or {})
    net = list(hp.pop("net_arch"))
    policy_kwargs: dict[str, Any] = {"net_arch": {"pi": net, "vf": net} if config.algo == "ppo" else net}
    if "log_std_init" in hp:
        policy_kwargs["log_std_init"] = hp.pop("log_std_init")
    if config.algo == "td3":
        sigma = float(hp.pop("action_noise"))
        dim = int(np.prod(env.action_space.shape))
        hp["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, sigma))
    return ALGORITHM_CLASSES[config.algo](
        "MlpPolicy", env, seed=config.training_seed(0) if seed is None else seed, device="cpu",
        verbose=verbose, tensorboard_log=tensorboard, policy_kwargs=policy_kwargs, **hp)


def pendulum_env(num_envs: int) -> VecNormalize:
    """``num_envs`` Gymnasium Pendulum-v1 envs in SB3's DummyVecEnv, normalised like the training env."""
    import gymnasium as gym

    return VecNormalize(VecMonitor(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * num_envs)))


def sb3_throughput(config: TrainingConfig, steps: int) -> dict[str, float]:
    """Env steps per second that SB3 sees with ``config``'s algorithm, hyperparameters and number
    of envs, learning from the first step (``learning_starts`` 0), over ``steps`` env steps: on the
    quarter-car training env and on Pendulum-v1 (its simulation is nearly free, so it measures
    SB3's own cost), in this process, one after the other."""
    out: dict[str, float] = {"steps": float(steps)}
    for name, env in (("mr_quarter_car", make_train_env(config)), ("pendulum_v1", pendulum_env(config.num_envs))):
        hp = {k: v for k, v in (config.hyperparameters or {}).items()}
        if config.off_policy:
            hp["learning_starts"] = 0
        model = new_model(TrainingConfig.from_json({**config.to_json(), "hyperparameters": hp}), env)
        start = time.perf_counter()
        model.learn(steps)
        out[name] = model.num_timesteps / (time.perf_counter() - start)
        env.close()
    return out
