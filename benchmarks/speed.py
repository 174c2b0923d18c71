"""Throughput of MRQuarterCar-v0 against references measured in the same run.

Targets (issue 2), at sim_dt = control_dt = 1 ms with pre-generated actions:
  * gym.make("MRQuarterCar-v0") steps/s >= 1.0 x gym.make("Pendulum-v1") steps/s;
  * the native vector env at N = 1024: env-steps/s >= 100 x the single env's and >= 50 x a
    SyncVectorEnv of 1024 single envs.
Each figure is the best of ``--repeats`` timed runs (less noise from other processes).

    python -m benchmarks.speed [--steps 20000] [--num-envs 1024] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable, Sequence

import gymnasium as gym
import mr_suspension_env  # noqa: F401  (registers the env)

FAST = {"sim_dt": 0.001, "control_dt": 0.001, "duration": 10.0, "max_episode_steps": 10_000}
# FAST passes the matching max_episode_steps, so the env's TimeLimit warning does not apply.
warnings.filterwarnings("ignore", message=".*registered with max_episode_steps.*")


def _best(run: Callable[[], float], repeats: int) -> float:
    return max(run() for _ in range(repeats))


def single_env_rate(make: Callable[[], gym.Env], steps: int, seed: int = 0) -> float:
    """Steps per second of one env, resetting at episode ends, actions drawn beforehand."""
    env = make()
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(1000)]
    env.reset(seed=seed)
    start = time.perf_counter()
    for k in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[k % 1000])
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - start)
    env.close()
    return rate


def vector_env_rate(make: Callable[[], gym.vector.VectorEnv], steps: int, seed: int = 0) -> float:
    """Env-steps per second (num_envs x steps / time) of a vector env with autoreset."""
    env = make()
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(100)]
    env.reset(seed=seed)
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % 100])
    rate = env.num_envs * steps / (time.perf_counter() - start)
    env.close()
    return rate


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="steps of each single-env run")
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--vector-steps", type=int, default=500, help="steps of each vector-env run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    n = args.num_envs
    # Warm-up: compile and load the kernels before anything is timed.
    single_env_rate(lambda: gym.make("MRQuarterCar-v0", **FAST), 100)
    vector_env_rate(lambda: gym.make_vec("MRQuarterCar-v0", num_envs=n, **FAST), 5)

    pendulum = _best(lambda: single_env_rate(lambda: gym.make("Pendulum-v1"), args.steps), args.repeats)
    single = _best(lambda: single_env_rate(lambda: gym.make("MRQuarterCar-v0", **FAST), args.steps),
                   args.repeats)
    native = _best(lambda: vector_env_rate(
        lambda: gym.make_vec("MRQuarterCar-v0", num_envs=n, **FAST), args.vector_steps), args.repeats)
    threaded = _best(lambda: vector_env_rate(
        lambda: gym.make_vec("MRQuarterCar-v0", num_envs=n, parallel=True, **FAST), args.vector_steps),
        args.repeats)
    # whole 1 s episodes, so that the autoreset of all N cars (new road realisations) is counted
    episodes = _best(lambda: vector_env_rate(
        lambda: gym.make_vec("MRQuarterCar-v0", num_envs=n, **{**FAST, "duration": 1.0,
                                                                "max_episode_steps": 1000}),
        3000), 1)
    sync = _best(lambda: vector_env_rate(
        lambda: gym.make_vec("MRQuarterCar-v0", num_envs=n, vectorization_mode="sync", **FAST),
        max(args.vector_steps // 25, 4)), args.repeats)

    figures = {"pendulum": pendulum, "single": single, "native_vector": native,
               "native_vector_threaded": threaded, "native_vector_with_resets": episodes, "sync_vector": sync}
    print(f"steps/s, best of {args.repeats} (sim_dt = control_dt = 1 ms, pre-generated actions)")
    print(f"  gym.make('Pendulum-v1')                 {pendulum:14,.0f}")
    print(f"  gym.make('MRQuarterCar-v0')             {single:14,.0f}   {single / pendulum:6.2f} x Pendulum   (target >= 1.0)")
    print(f"  native vector env, N = {n:<5d}           {native:14,.0f}   {native / single:6.1f} x single     (target >= 100)")
    print(f"  SyncVectorEnv of {n} single envs      {sync:14,.0f}   {native / sync:6.1f} x: native / sync (target >= 50)")
    print(f"  native, parallel=True (threads)        {threaded:14,.0f}   {threaded / single:6.1f} x single")
    print(f"  native, 1 s episodes incl. resets      {episodes:14,.0f}   {episodes / single:6.1f} x single")
    return figures


if __name__ == "__main__":
    main()
