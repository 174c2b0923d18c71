"""RLlib PPO on MRQuarterCar-v0 through the env's native vector env.

RLlib's env runners build their envs with ``gym.make_vec(env, num_envs, vectorization_mode=
config.gym_env_vectorize_mode)``; ``gym_env_vectorize_mode="vector_entry_point"`` makes that the
registered ``vector_entry_point`` (one batched ``MRQuarterCarVectorEnv``) instead of a
SyncVectorEnv of single envs. The runner treats the observation of the step after an episode's
end as the next episode's reset observation, which is the vector env's default autoreset mode,
``NEXT_STEP`` (checked by :func:`build`). The action (a current) is the policy's output
unsquashed from [-1, 1] to the action space, 0-3 A.

RLlib pins an older Gymnasium than the core install (ray[rllib] 2.61 requires gymnasium
1.2.2), so it lives in its own environment:

    pip install "torch==2.13.0" "gymnasium==1.2.2" "ray[rllib]" -e .
    python -m benchmarks.train.rllib_ppo [--iterations 5] [--num-envs 64] [--env-runners 0]
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

import mr_suspension_env  # noqa: F401  (registers the env)

from benchmarks.cli import Parser, count, positive_float
from benchmarks.execution.ray_backend import connect

__all__ = ["ENV", "build", "policy_currents", "main"]

ENV = "mr_suspension_env:MRQuarterCar-v0"


def build(num_envs: int = 64, env_runners: int = 0, duration: float = 2.0, seed: int = 0,
          batch: int | None = None, env_config: Mapping[str, Any] | None = None) -> Any:
    """A PPO algorithm on ``num_envs`` quarter cars per env runner (``env_runners`` remote
    runners; 0: sampling in this process), ``duration`` s episodes."""
    connect()  # a new local Ray (RLlib would join any Ray running here)
    import gymnasium as gym
    from ray.rllib.algorithms.ppo import PPOConfig

    config = {"duration": duration, **dict(env_config or {})}
    probe = gym.make_vec(ENV, num_envs=1, vectorization_mode="vector_entry_point", **config)
    mode = probe.metadata.get("autoreset_mode")
    probe.close()
    if mode != gym.vector.AutoresetMode.NEXT_STEP:
        raise ValueError(f"RLlib's env runner needs NEXT_STEP autoreset, the env has {mode}")
    steps = int(round(duration / 0.005))
    batch = batch or max(num_envs * max(env_runners, 1) * min(steps, 200), 256)
    ppo = (PPOConfig()
           .environment(ENV, env_config=config)
           .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=num_envs,
                        gym_env_vectorize_mode="vector_entry_point", rollout_fragment_length="auto")
           .training(train_batch_size_per_learner=batch, minibatch_size=min(batch, 512), num_epochs=4, lr=3e-4)
           .debugging(seed=seed))
    return ppo.build_algo()


def policy_currents(algo: Any, observations: np.ndarray) -> np.ndarray:
    """The trained policy's deterministic currents [A] for a batch of observations, mapped to the
    action space as the env runner maps them."""
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    module = algo.get_module()
    with torch.no_grad():
        out = module.forward_inference({Columns.OBS: torch.as_tensor(observations, dtype=torch.float32)})
    dist = module.get_inference_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
    raw = dist.to_deterministic().sample().numpy()
    space = algo.env_runner.env.unwrapped.single_action_space if algo.env_runner is not None else None
    if space is None:  # pragma: no cover - the local runner exists with env_runners=0
        raise RuntimeError("no local env runner to read the action space from")
    return np.stack([unsquash_action(a, space) for a in raw])


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = Parser(prog="python -m benchmarks.train.rllib_ppo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=count(1), default=5, help="PPO iterations (default 5)")
    parser.add_argument("--num-envs", type=count(1), default=64, help="quarter cars per env runner (default 64)")
    parser.add_argument("--env-runners", type=count(0), default=0, help="remote env runners (default 0: local)")
    parser.add_argument("--duration", type=positive_float, default=2.0, help="episode length [s] (default 2)")
    parser.add_argument("--seed", type=count(0), default=0)
    args = parser.parse_args(argv)
    if args.iterations < 1 or args.num_envs < 1 or args.env_runners < 0:
        parser.error("--iterations and --num-envs must be >= 1, --env-runners >= 0")
    algo = build(args.num_envs, args.env_runners, args.duration, args.seed)
    rows = []
    try:
        for i in range(args.iterations):
            result = algo.train()
            runners = result.get("env_runners", {})
            row = {"iteration": i + 1, "env_steps": int(runners.get("num_env_steps_sampled_lifetime", 0)),
                   "episode_return_mean": float(runners.get("episode_return_mean", float("nan")))}
            rows.append(row)
            print(f"iteration {row['iteration']}: {row['env_steps']} env steps, "
                  f"mean episode return {row['episode_return_mean']:.3f}")
        print(f"env runner's env: {type(algo.env_runner.env.unwrapped).__name__}")
    finally:
        algo.stop()
    return rows


if __name__ == "__main__":
    main()
