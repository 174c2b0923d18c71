"""What the laws that see the road ahead cost: PreviewLQR's share of a benchmark run and MPC's
solver time per control step, measured in one process.

    python -m benchmarks.speed.preview [--seeds 5] [--duration 10] [--mpc-steps 200]

PreviewLQR: every default benchmark policy is timed on the whole road suite, each in the env
the benchmark gives it (the preview-lqr one with its 50-point preview); the figure is the
preview-lqr time over the sum of all the others (what it adds to a run; target <= 20 %).
MPC: ``mpc-steps`` control steps of the registry's MPC (0.1 s horizon, 20 periods) on one
ISO C road, solver wall time per step. Prints a table; writes nothing.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from controllers import registry
from mr_suspension_env import MRQuarterCarEnv
from mr_suspension_env.evaluation import evaluate_policy_on_suite
from mr_suspension_env.suites import ROAD_SUITE

from benchmarks.cli import Parser, count, positive_float
from benchmarks.compare.catalogue import BENCHMARK_OBSERVATION, env_kwargs_for


def time_policies(n_seeds: int, duration: float) -> dict[str, float]:
    """Wall time [s] of each default registry policy on the whole suite."""
    times = {}
    for name in registry.names(optional=False):
        start = time.perf_counter()
        evaluate_policy_on_suite(registry.factory(name), name=name, cases=ROAD_SUITE, n_seeds=n_seeds,
                                 env_kwargs={"duration": duration,
                                             **env_kwargs_for(name, BENCHMARK_OBSERVATION)})
        times[name] = time.perf_counter() - start
    return times


def mpc_seconds_per_step(steps: int) -> float:
    """Solver wall time per control step of the registry's MPC on ISO C at 72 km/h."""
    spec = registry.get("mpc")
    env = MRQuarterCarEnv(road="iso-C-72", duration=steps * 0.005,
                          **spec.env_kwargs(BENCHMARK_OBSERVATION))
    mpc = spec.make(env)
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs, *_ = env.step(mpc.predict(obs)[0])
    return mpc.seconds_per_step


def main(argv: Sequence[str] | None = None) -> None:
    parser = Parser(prog="python -m benchmarks.speed.preview", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count(1), default=5, help="seeds per road (default 5)")
    parser.add_argument("--duration", type=positive_float, default=10.0, help="episode length [s] (default 10)")
    parser.add_argument("--mpc-steps", type=count(0), default=200, help="MPC control steps to time (0: skip)")
    args = parser.parse_args(argv)
    evaluate_policy_on_suite(registry.factory("skyhook"), name="warm-up", cases=ROAD_SUITE[:1], n_seeds=1,
                             env_kwargs={"duration": 0.1, **env_kwargs_for("preview-lqr", BENCHMARK_OBSERVATION)})
    times = time_policies(args.seeds, args.duration)
    others = sum(t for name, t in times.items() if name != "preview-lqr")
    print("| policy | wall time [s] |\n|---|---|")
    for name, seconds in times.items():
        print(f"| {name} | {seconds:.2f} |")
    share = times["preview-lqr"] / others
    print(f"\npreview-lqr adds {100 * share:.1f} % to a run of the other {len(times) - 1} policies "
          f"(target <= 20 %)")
    if args.mpc_steps:
        per_step = mpc_seconds_per_step(args.mpc_steps)
        print(f"MPC (0.1 s horizon, 20 periods): {1e3 * per_step:.1f} ms of solver time per control "
              f"step ({per_step / 0.005:.1f} x real time at 5 ms control)")


if __name__ == "__main__":
    main()
