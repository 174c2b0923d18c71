"""Opt-in warm start (``mr-train-agent --warm-start CONTROLLER``): behaviour cloning of a
classical controller before RL. Never part of the default, from-scratch training.

1. drive ``demo_steps`` env steps with the controller's currents plus Gaussian noise
   (``demo_noise``, in unit-action units) on the training env; this fits the VecNormalize
   statistics and, off-policy, fills the replay buffer with these transitions;
2. behaviour cloning: ``bc_steps`` Adam steps (batch 1024) regressing the policy's deterministic
   action on the controller's (PPO also fits its value function to the demonstrations'
   discounted normalised returns);
3. off-policy: ``critic_warmup_steps`` gradient steps on the demonstrations with the actor held at
   its cloned weights, so that the first actor updates of RL follow a trained critic.

A warm-started agent is reported as such (``TRAINING.md``, its ``observation_names.json``) and is
never written under the from-scratch reference agent's name.
"""

from __future__ import annotations

import copy
import math
import time
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
from benchmarks.train.sb3.config import TrainingConfig, WarmStartConfig
from controllers import registry
from controllers.agents.action import UnitActionMapping

__all__ = ["warm_start"]


def _adapter_of(env: VecEnv) -> SB3VecEnvAdapter:
    inner: Any = env
    while not isinstance(inner, SB3VecEnvAdapter):
        inner = inner.venv
    return inner


def _demonstrations(model: BaseAlgorithm, env: VecNormalize, config: TrainingConfig,
                    warm: WarmStartConfig) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Drive the demonstrator (step 1); returns normalised observations, target unit actions,
    raw rewards and dones per step."""
    adapter = _adapter_of(env)
    mapping = adapter.action_mapping
    if mapping != UnitActionMapping((0.0,), (float(adapter.damper.max_current),)):
        raise SystemExit("mr-train-agent: --warm-start demonstrates currents; it needs the env's current action "
                         f"(the env acts in [{mapping.low}, {mapping.high}])")
    demo = registry.get(warm.controller).make(adapter.venv)
    n = env.num_envs
    rng = np.random.default_rng(config.seed)
    obs = env.reset()
    raw = env.get_original_obs()
    if config.off_policy:
        model._last_obs, model._last_original_obs = obs, raw  # type: ignore[attr-defined]
    raws, targets, rewards, dones_seen = [], [], [], []
    starts = np.ones(n, dtype=np.bool_)
    for _ in range(max(1, math.ceil(warm.demo_steps / n))):
        actions, _ = demo.predict(raw, episode_start=starts)
        target = mapping.to_unit(actions).reshape(n, mapping.dim)
        action = np.clip(target + warm.demo_noise * rng.standard_normal(target.shape), -1.0, 1.0).astype(np.float32)
        new_obs, reward, dones, infos = env.step(action)
        raws.append(raw)
        targets.append(target)
        rewards.append(env.get_original_reward())
        dones_seen.append(dones)
        if config.off_policy:
            model._store_transition(  # type: ignore[attr-defined]
                model.replay_buffer, action, new_obs, reward, dones, infos)
        raw = env.get_original_obs()
        starts = dones
    x = env.normalize_obs(np.concatenate(raws)).astype(np.float32)
    return x, np.concatenate(targets).astype(np.float32), rewards, dones_seen


def _discounted_returns(env: VecNormalize, rewards: list[np.ndarray], dones: list[np.ndarray],
                        gamma: float) -> np.ndarray:
    """Discounted normalised returns of the demonstrations (the last 5 / (1 - gamma) steps cut)."""
    r = env.normalize_reward(np.array(rewards))
    d = np.array(dones)
    g = np.zeros_like(r)
    running = np.zeros(r.shape[1])
    for t in range(len(r) - 1, -1, -1):
        running = r[t] + gamma * running * (1.0 - d[t])
        g[t] = running
    keep = max(1, len(r) - int(5 / (1.0 - gamma)))
    return g[:keep].reshape(-1).astype(np.float32)


def warm_start(model: BaseAlgorithm, env: VecNormalize, config: TrainingConfig) -> dict[str, Any]:
    """Warm-start ``model`` on ``env`` from ``config.warm_start`` (module docstring); returns
    its record for the training report."""
    import torch as th
    from stable_baselines3.common.logger import configure

    warm = config.warm_start
    if warm is None:
        raise ValueError("config.warm_start is None: nothing to warm-start from")
    started = time.time()
    x, y, rewards, dones = _demonstrations(model, env, config, warm)
    returns = None if config.off_policy else _discounted_returns(env, rewards, dones, config.gamma)
    rng = np.random.default_rng(config.seed + 1)
    policy = model.policy
    policy.set_training_mode(True)
    actor = getattr(model, "actor", None)
    parameters = list(actor.parameters()) if config.off_policy else list(policy.parameters())
    optimizer = th.optim.Adam(parameters, lr=1e-3)
    bc_loss = float("nan")
    for _ in range(warm.bc_steps):
        rows = rng.integers(0, len(x), 1024)
        obs_t = th.as_tensor(x[rows], device=policy.device)
        target_t = th.as_tensor(y[rows], device=policy.device)
        if config.algo == "sac":
            mean, log_std, _ = actor.get_action_dist_params(obs_t)
            bc = th.nn.functional.mse_loss(th.tanh(mean), target_t)
            loss = bc + 0.1 * ((log_std + 1.0) ** 2).mean()   # exploration std about 0.37
        elif config.algo == "td3":
            loss = bc = th.nn.functional.mse_loss(actor(obs_t), target_t)
        else:
            bc = th.nn.functional.mse_loss(policy.get_distribution(obs_t).distribution.mean, target_t)
            loss = bc
            value_rows = rows[rows < len(returns)]
            if value_rows.size:
                values = policy.predict_values(th.as_tensor(x[value_rows], device=policy.device)).flatten()
                loss = loss + 0.5 * th.nn.functional.mse_loss(values, th.as_tensor(returns[value_rows]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        bc_loss = float(bc.detach())
    warmup = warm.critic_warmup_steps if config.off_policy else 0
    if warmup:
        cloned = copy.deepcopy(actor.state_dict())
        log_ent = getattr(model, "log_ent_coef", None)
        ent = None if log_ent is None else log_ent.detach().clone()
        model.set_logger(configure(None, []))
        model.train(gradient_steps=warmup, batch_size=model.batch_size)  # type: ignore[attr-defined]
        model._custom_logger = False
        actor.load_state_dict(cloned)
        if getattr(model, "actor_target", None) is not None:
            model.actor_target.load_state_dict(cloned)  # type: ignore[attr-defined]
        if ent is not None:
            with th.no_grad():
                log_ent.copy_(ent)
    if config.off_policy:
        model.learning_starts = 0  # type: ignore[attr-defined]
    return {"controller": warm.controller, "env_steps": len(x), "bc_steps": warm.bc_steps,
            "bc_mse": bc_loss, "critic_warmup_steps": warmup, "wall_time_s": time.time() - started}
