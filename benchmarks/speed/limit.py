"""Speed of the offline optimal semi-active bound on one 10 s road, pinned to one core.

One ISO 8608 class C road at 20 m/s, 10 s at 5 ms control (2000 currents, 10 000 RK4 steps at
1 ms), solved by ``mr_suspension_env.optimal.optimal_currents`` from the skyhook law's currents
on the same road. Reports the wall time (building the problem included), IPOPT's iterations
and status, and the objective against passive 0 A and skyhook (replayed through the env).
Target: <= 20 s on one core.

    python -m benchmarks.speed.limit [--duration 10] [--seed 0] [--objective body_acc_rms]
                                     [--jit]
"""

from __future__ import annotations

import os

# one core: BLAS/OpenMP pools of one thread, set before numpy and casadi load them
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from typing import Any  # noqa: E402

from controllers import SkyhookController  # noqa: E402
from benchmarks.cli import Parser, count, positive_float  # noqa: E402
from controllers.rollout import policy_currents, replay  # noqa: E402
from mr_suspension_env.optimal import OBJECTIVES, optimal_currents, road_samples_for  # noqa: E402
from mr_suspension_env.roads import ISO8608  # noqa: E402
from mr_suspension_env.simulation import SuspensionTask  # noqa: E402

TARGET_S = 20.0


def _pin_to_one_core() -> str:
    """Restrict this process to one CPU where the OS allows it; a note on what was done."""
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity here)"
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return f"pinned to CPU {cpu}"


def run(duration: float, seed: int, objective: str, jit: bool) -> dict[str, Any]:
    """Solve one road; the figures of the solve and of the reference laws."""
    road = ISO8608("C", speed=20.0)
    task = SuspensionTask(road=road, duration=duration, sim_dt=0.001, control_dt=0.005)
    samples = road_samples_for(task, road, seed)
    skyhook_currents, skyhook = policy_currents(task, road, seed, SkyhookController)
    result = optimal_currents(task, samples, objective, warm_start=skyhook_currents, jit=jit)
    replayed = replay(task, road, seed, result.currents)
    return {"objective": objective, "wall_time_s": result.wall_time, "iterations": result.iterations,
            "status": result.status, "value": result.value, "replayed": replayed[objective] ** 2,
            "passive": result.passive_value, "skyhook": skyhook[objective] ** 2,
            "constraint_violation": result.constraint_violation, "n_steps": task.n_steps}


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = Parser(prog="python -m benchmarks.speed.limit", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=positive_float, default=10.0, help="road length [s]")
    parser.add_argument("--seed", type=count(0), default=0, help="road seed (the env's reset seed)")
    parser.add_argument("--objective", choices=[*OBJECTIVES, "all"], default="all")
    parser.add_argument("--jit", action="store_true", help="compile the model to C (needs a C compiler)")
    args = parser.parse_args(argv)
    note = _pin_to_one_core()
    objectives = list(OBJECTIVES) if args.objective == "all" else [args.objective]
    print(f"ISO 8608 C at 20 m/s, {args.duration:g} s, 5 ms control, 1 ms RK4, seed {args.seed}; "
          f"{note}; jit {'on' if args.jit else 'off'}")
    rows = []
    for objective in objectives:
        row = run(args.duration, args.seed, objective, args.jit)
        rows.append(row)
        verdict = "meets" if row["wall_time_s"] <= TARGET_S else "misses"
        print(f"{objective}: {row['wall_time_s']:.2f} s ({verdict} the {TARGET_S:g} s target), "
              f"{row['iterations']} iterations, {row['status']}, "
              f"constraint violation {row['constraint_violation']:.1e}")
        print(f"  objective (metric squared) [m^2/s^4]: bound {row['value']:.6f} "
              f"(env replay {row['replayed']:.6f}), passive 0 A {row['passive']:.6f} "
              f"({100 * (row['value'] / row['passive'] - 1):+.1f} %), skyhook {row['skyhook']:.6f} "
              f"({100 * (row['value'] / row['skyhook'] - 1):+.1f} %)")
    return rows


if __name__ == "__main__":
    main()
