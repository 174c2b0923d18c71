"""The training envs, the SB3 models of a :class:`~benchmarks.train.sb3.config.TrainingConfig`, and
the throughput check against SB3 on Pendulum-v1.

Training env: ``VecNormalize(VecMonitor([VecRewardScale]([VecTermNormalize]([VecWkComfort](SB3VecEnvAdapter)))))``,
one native vector env of ``num_envs`` cars on :func:`~mr_suspension_env.suites.training_roads`
(and, with ``twin_current``, their common-road twins), built with the config's ``env_kwargs``.
The held-out evaluation env is the same without twins on its own seeds (the seed plan), with
frozen statistics and raw rewards.

Reproducibility: :func:`make_deterministic` selects torch's deterministic kernels and a fixed
number of CPU threads; the model's seed (the seed plan's training seed) seeds torch, NumPy, the
action space and the training env's roads, so a rerun with the same config gives the same weights.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
from controllers.agents.policies import PrivilegedCriticPolicy, actor_columns
from benchmarks.train.sb3.config import ConfigError, TrainingConfig
from benchmarks.train.sb3.wrappers import VecRewardScale, VecTermNormalize, VecWkComfort

__all__ = ["ALGORITHM_CLASSES", "make_train_env", "make_eval_env", "new_model", "check_model", "policy_kwargs_of",
           "freeze_exploration", "make_deterministic",
           "sb3_throughput", "pendulum_env"]

ALGORITHM_CLASSES: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}
#: Hyperparameters read by the trainer, not passed to the SB3 constructor.
_OWN_KEYS = ("actor_net", "critic_net", "policy_kwargs", "log_std_init", "freeze_log_std", "actor_observation")


def _monitored(config: TrainingConfig, num_envs: int, training: bool = True) -> VecEnv:
    twin = {"twin_current": config.twin_current} if training and config.twin_current is not None else {}
    try:
        full = config.wk_shaping or (training and config.term_normalisation)
        venv: VecEnv = SB3VecEnvAdapter(num_envs, infos="full" if full else "episode", **twin,
                                        **dict(config.env_kwargs))
    except (TypeError, ValueError) as error:
        raise SystemExit(f"mr-train-agent: the env does not take these env options ({error}); fix "
                         f"--env-kwargs or the env flags (env options: {dict(config.env_kwargs)})") from error
    if config.wk_shaping:
        venv = VecWkComfort(venv)
    if training and config.term_normalisation:
        venv = VecTermNormalize(venv)
    if config.reward_scale is not None:
        venv = VecRewardScale(venv, config.reward_scale)
    return VecMonitor(venv)


def make_train_env(config: TrainingConfig) -> VecNormalize:
    """The training env (module docstring), observations and rewards normalised."""
    return VecNormalize(_monitored(config, config.num_envs), norm_obs=True, norm_reward=True, gamma=config.gamma)


def make_eval_env(config: TrainingConfig) -> VecNormalize:
    """The held-out evaluation env (``training=False``, raw rewards); SB3's ``EvalCallback`` syncs
    its observation statistics from the training env before each evaluation."""
    return VecNormalize(_monitored(config, config.eval_envs, training=False), training=False, norm_obs=True,
                        norm_reward=False, gamma=config.gamma)


def make_deterministic(threads: int = 1) -> None:
    """Deterministic torch kernels on ``threads`` CPU threads (reruns give the same weights)."""
    import torch

    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(max(1, int(threads)))


def policy_kwargs_of(config: TrainingConfig) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of ``config``: the actor and critic layers as ``net_arch``
    (``pi``/``vf`` for PPO, ``pi``/``qf`` for SAC and TD3), ``log_std_init`` and the config's
    extra ``policy_kwargs`` (``activation_fn`` given by its torch.nn class name, e.g. "Tanh")."""
    import torch

    hp = config.hyperparameters or {}
    critic = "vf" if config.algo == "ppo" else "qf"
    kwargs: dict[str, Any] = {"net_arch": {"pi": list(hp["actor_net"]), critic: list(hp["critic_net"])}}
    if "log_std_init" in hp:
        kwargs["log_std_init"] = float(hp["log_std_init"])
    for key, value in (hp["policy_kwargs"] or {}).items():
        if key == "activation_fn":
            function = getattr(torch.nn, str(value), None)
            if not (isinstance(function, type) and issubclass(function, torch.nn.Module)):
                raise ConfigError(f"policy_kwargs activation_fn must name a torch.nn module (e.g. Tanh, ReLU), "
                                  f"got {value!r}")
            value = function
        kwargs[key] = dict(value) if isinstance(value, Mapping) else value
    return kwargs


def freeze_log_std(model: BaseAlgorithm) -> None:
    """Stop learning the policy's exploration std: no gradient reaches its ``log_std`` parameter
    (PPO, A2C; SAC with gSDE), so it stays at ``exp(log_std_init)``. ValueError without one."""
    import torch

    policy = model.policy
    holder = getattr(policy, "actor", None) or policy
    log_std = getattr(holder, "log_std", None)
    if not isinstance(log_std, torch.nn.Parameter):
        raise ConfigError(f"freeze_log_std needs a learned log_std parameter ({type(model).__name__}"
                          f"{' with use_sde' if isinstance(model, SAC) else ''})")
    log_std.requires_grad_(False)


def freeze_exploration(model: BaseAlgorithm, config: TrainingConfig) -> None:
    """:func:`freeze_log_std` if the config asks for it (new and reloaded models alike)."""
    if (config.hyperparameters or {}).get("freeze_log_std"):
        freeze_log_std(model)


def new_model(config: TrainingConfig, env: GymEnv, *, tensorboard: str | None = None, verbose: int = 0,
              seed: int | None = None) -> BaseAlgorithm:
    """A new SB3 model of ``config.algo`` with the config's hyperparameters on ``env`` (CPU),
    seeded with ``seed`` (default: the seed plan's first training seed of the run)."""
    hp = {k: v for k, v in (config.hyperparameters or {}).items() if k not in _OWN_KEYS}
    rate = hp["learning_rate"]
    if isinstance(rate, str):  # "lin_<initial>": SB3's progress_remaining goes from 1 to 0
        hp["learning_rate"] = LinearSchedule(float(rate[4:]), 0.0, 1.0)
    if config.algo == "td3":
        sigma = float(hp.pop("action_noise"))
        dim = int(np.prod(env.action_space.shape))
        hp["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, sigma))
    policy: Any = "MlpPolicy"
    policy_kwargs = policy_kwargs_of(config)
    seen = (config.hyperparameters or {}).get("actor_observation")
    if seen:
        names = env.get_attr("observation_names", [0])[0]
        try:
            policy_kwargs["actor_columns"] = actor_columns(names, seen)
        except ValueError as error:
            raise ConfigError(f"actor_observation: {error}") from None
        policy = PrivilegedCriticPolicy
    model = ALGORITHM_CLASSES[config.algo](
        policy, env, seed=config.training_seed(0) if seed is None else seed, device="cpu",
        verbose=verbose, tensorboard_log=tensorboard, policy_kwargs=policy_kwargs, **hp)
    freeze_exploration(model, config)
    return model


def check_model(config: TrainingConfig) -> None:
    """ConfigError naming the hyperparameters unless SB3 builds ``config``'s model (on a
    one-car env, before any training): bad ``policy_kwargs`` fail here, not after the setup."""
    env = VecNormalize(SB3VecEnvAdapter(1, **{**dict(config.env_kwargs), "duration": 0.1}))
    try:
        new_model(config, env)
    except ConfigError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError, AssertionError, RuntimeError) as error:
        hp = {k: v for k, v in (config.hyperparameters or {}).items()
              if k in ("actor_net", "critic_net", "policy_kwargs")}
        raise ConfigError(f"SB3 cannot build {config.algo.upper()} with these hyperparameters ({error}); "
                          f"networks and policy_kwargs: {hp}") from None
    finally:
        env.close()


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
