"""Roll a policy out on one seeded episode of the single env: its applied currents and metrics.

``policy_currents`` gives a classical law's currents on a road realisation (the offline bound's
warm start); ``replay`` plays a current sequence open loop (``OpenLoopPolicy``) and returns the
env's episode metrics, the check that an optimiser's sequence scores in the env as it did in the
optimiser.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mr_suspension_env.env import MRQuarterCarEnv
from mr_suspension_env.roads import Road
from mr_suspension_env.simulation import SuspensionTask, make_task

from controllers.open_loop import OpenLoopPolicy

__all__ = ["policy_currents", "replay"]


def _env(task: SuspensionTask, road: Road | str | None) -> Any:
    """An MRQuarterCarEnv on the task's settings, driving ``road`` (default the task's)."""
    return MRQuarterCarEnv(params=task.params, damper=task.damper,
                           road=task.road_for(0) if road is None else road, sim_dt=task.sim_dt,
                           control_dt=task.control_dt, duration=task.duration,
                           observation=task.observation, reward_weights=task.reward_weights)


def _episode(env: Any, seed: int | None, policy: Any) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """Run one episode of ``policy`` from ``reset(seed=seed)``: the applied currents [A] and the
    episode metrics."""
    observation, _ = env.reset(seed=seed)
    applied: list[float] = []
    start = True
    while True:
        action, _ = policy.predict(observation, episode_start=start, deterministic=True)
        start = False
        observation, _, terminated, truncated, info = env.step(action)
        applied.append(info["current"])
        if terminated or truncated:
            return np.array(applied), info["episode_metrics"]


def policy_currents(task: SuspensionTask | Mapping[str, Any], road: Road | str | None,
                    seed: int | None, make_policy: Callable[[Any], Any]
                    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """The currents [A] a policy applies on the road of ``reset(seed=seed)`` and its episode
    metrics: a warm start from a classical law, e.g. ``make_policy=SkyhookController``."""
    task = task if isinstance(task, SuspensionTask) else make_task(**task)
    env = _env(task, road)
    return _episode(env, seed, make_policy(env))


def replay(task: SuspensionTask | Mapping[str, Any], road: Road | str | None, seed: int | None,
           currents: ArrayLike) -> dict[str, Any]:
    """The env's episode metrics of ``currents`` (n_steps,) [A] played open loop
    (``controllers.OpenLoopPolicy``) on the road of ``reset(seed=seed)``."""
    task = task if isinstance(task, SuspensionTask) else make_task(**task)
    env = _env(task, road)
    return _episode(env, seed, OpenLoopPolicy(env, currents))[1]
