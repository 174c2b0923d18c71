"""The SB3 adapter's throughput beside a lean VecEnv wrapper over the same native vector env.

Target: ``SB3VecEnvAdapter`` (default ``infos="episode"``) at least as fast as the lean wrapper
below, which hands SB3 nothing but what its algorithms read (observations, rewards, dones, and
on a final step the terminal observation and the truncation flag). Both drive the same
``MRQuarterCarVectorEnv`` settings with the same pre-drawn actions, timed in this process one
after the other (best of ``--repeats``); ``infos="full"`` (every per-env scalar every step) is
reported beside them.

    python -m benchmarks.speed.sb3_adapter [--num-envs 64] [--steps 4000] [--repeats 3]
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from benchmarks.cli import Parser, count
from benchmarks.train.sb3.vec_env import SB3VecEnvAdapter
from mr_suspension_env.suites import training_roads
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

__all__ = ["LeanVecEnv", "rates", "main"]


class LeanVecEnv(VecEnv):
    """The least an SB3 ``VecEnv`` over the native vector env can do (the reference of the
    measurement, not for training: no seeding, attributes or episode metrics)."""

    def __init__(self, venv: MRQuarterCarVectorEnv) -> None:
        self.venv = venv
        low, high = venv.single_action_space.low, venv.single_action_space.high
        self._scale, self._offset = (high - low) / 2.0, (high + low) / 2.0
        from gymnasium import spaces
        super().__init__(venv.num_envs, venv.single_observation_space,
                         spaces.Box(-1.0, 1.0, venv.single_action_space.shape, np.float32))
        self._actions: NDArray[Any] | None = None

    def reset(self) -> NDArray[np.float32]:
        return self.venv.reset(seed=0)[0]

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = np.clip(actions, -1.0, 1.0) * self._scale + self._offset

    def step_wait(self) -> Any:
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)  # type: ignore[arg-type]
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i] = {"terminal_observation": info["final_obs"][i],
                        "TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.venv, attr_name)] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise NotImplementedError

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        raise NotImplementedError

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


def _rate(env: VecEnv, actions: NDArray[np.float32]) -> float:
    env.reset()
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    return len(actions) * env.num_envs / (time.perf_counter() - start)


def rates(num_envs: int, steps: int, repeats: int, env_kwargs: dict[str, Any] | None = None) -> dict[str, float]:
    """Env steps/s of the lean wrapper and of the adapter (both info modes), best of ``repeats``."""
    kwargs = {"action": "force", "observation": ("deflection", "deflection_rate", "body_vel", "body_acc",
                                                  "wheel_vel", "current", "wk_state"), **(env_kwargs or {})}
    roads = training_roads(num_envs)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, num_envs, 1)).astype(np.float32)
    makers: dict[str, Callable[[], VecEnv]] = {
        "lean": lambda: LeanVecEnv(MRQuarterCarVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP,
                                                         road=roads, **kwargs)),
        "adapter": lambda: SB3VecEnvAdapter(num_envs, road=roads, **kwargs),
        "adapter_full_infos": lambda: SB3VecEnvAdapter(num_envs, road=roads, infos="full", **kwargs)}
    envs = {name: make() for name, make in makers.items()}
    for env in envs.values():
        _rate(env, actions[:10])  # compile and warm up
    best = {name: 0.0 for name in envs}
    for _ in range(repeats):  # interleaved, so that drifts of the machine hit all alike
        for name, env in envs.items():
            best[name] = max(best[name], _rate(env, actions))
    return best


def main(argv: Sequence[str] | None = None) -> int:
    parser = Parser(prog="python -m benchmarks.speed.sb3_adapter", description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-envs", type=count(1), default=64)
    parser.add_argument("--steps", type=count(10), default=4000, help="vector steps per timing (default 4000)")
    parser.add_argument("--repeats", type=count(1), default=3)
    args = parser.parse_args(argv)
    best = rates(args.num_envs, args.steps, args.repeats)
    for name, value in best.items():
        print(f"{name:>20}: {value:12,.0f} env steps/s  ({value / best['lean']:.2f} x lean)")
    ok = best["adapter"] >= best["lean"]
    print(f"target adapter >= lean wrapper: {'met' if ok else 'NOT met'} ({best['adapter'] / best['lean']:.2f} x)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
