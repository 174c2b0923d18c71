"""Ray backend against serial: the full benchmark suite, the limit's solves, Ray's overheads and a
projected scaling table.

Measures, on this machine (``--workers`` CPUs for Ray, default all):

* the full suite (every default policy on the 19 roads, 5 seeds, 10 s; no limit rows, no unit
  store) serial, on a Ray started by the run (start-up and shut-down included, what a command
  line pays) and on a Ray already running (what a job on a running cluster pays); for the default
  split (one unit per policy) and ``--unit-roads 1`` (one per policy x road); the three must give
  identical results, which is checked;
* the limit's solves (``--limit-roads`` of the suite, ``--limit-seeds`` each, ``--limit-duration``
  s roads; a fresh cache each time) serial, over local processes and as Ray tasks;
* Ray's start-up (``ray.init`` to the first task's result) and shut-down, and its per-task
  overhead (no-op tasks through ``run_units``, units/s);
* a projection of units/s and of the full suite's wall time for 8, 64 and 512 CPUs from the
  measured per-unit costs and per-task overhead, under the assumptions printed with it.

Writes ``ray_speed.json`` and ``ray_speed.md`` to ``--out`` (default ``runs/ray_speed/``).

    python -m benchmarks.speed.scale_out [--workers 2] [--limit-roads iso-C-72 bump-50mm]
                                   [--limit-seeds 2] [--limit-duration 2] [--no-limit]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers.agents import benchmark_agents, shipped_agent_folders
from mr_suspension_env.suites import ROAD_SUITE, suite_index

from benchmarks.cli import Parser, count, guarded, positive_float
from benchmarks.compare.catalogue import BENCHMARK_OBSERVATION, policy_names
from benchmarks.compare.units import evaluate_unit, policy_units, run_policies
from benchmarks.execution.ray_backend import connect, disconnect
from benchmarks.execution.runner import Execution, available_cpus, run_units
from benchmarks.limit.rows import solve_limits, suite_units
from benchmarks.limit.units import LimitCache
from benchmarks.reporting import RUNS, markdown_table, write_atomic, write_json

__all__ = ["main", "project"]


def _noop(unit: int) -> dict[str, np.ndarray]:
    return {"unit": np.array(unit)}


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    value = fn()
    return time.perf_counter() - start, value


def _suite(unit_roads: int | None, execution: Execution = Execution()) -> dict[str, Any]:
    agents = benchmark_agents(shipped_agent_folders(), shipped=True)
    roads = [case.name for case in ROAD_SUITE]
    return run_policies(policy_names(agents), roads, 5, 10.0, BENCHMARK_OBSERVATION, agents, unit_roads=unit_roads,
                        execution=execution)


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return list(a) == list(b) and all(
        np.array_equal(a[n].metrics[k], b[n].metrics[k]) for n in a for k in a[n].metrics)


def _unit_seconds(unit: Any) -> dict[str, np.ndarray]:
    """The wall time of one benchmark unit, measured where it runs."""
    seconds, _ = _timed(lambda: evaluate_unit(unit))
    return {"seconds": np.array(seconds)}


def _unit_costs(unit_roads: int | None) -> list[float]:
    """The wall time of each unit of the full suite on a Ray worker (one thread, as every Ray
    task runs), one unit at a time on a one-CPU Ray so that the units do not compete."""
    agents = benchmark_agents(shipped_agent_folders(), shipped=True)
    units = policy_units(policy_names(agents), [c.name for c in ROAD_SUITE], 5, 10.0, BENCHMARK_OBSERVATION,
                         agents, unit_roads)
    connect(None, 1)
    on_ray = Execution(backend="ray")
    try:
        run_units(_unit_seconds, units[:1], on_ray)  # the worker's imports and compiles
        return [float(r["seconds"]) for r in run_units(_unit_seconds, units, on_ray)]
    finally:
        disconnect()


def project(costs: Sequence[float], task_overhead: float, startup: float, cpus: int) -> dict[str, float]:
    """Units/s and full-suite wall time on ``cpus`` CPUs (see the assumptions in ``ASSUMPTIONS``)."""
    costs = sorted(costs, reverse=True)
    total = float(sum(costs))
    compute = max(costs[0], total / cpus)          # longest unit or perfect balance
    dispatch = len(costs) * task_overhead          # the driver submits and collects one by one
    wall = startup + max(compute, dispatch)
    return {"cpus": cpus, "units": len(costs), "units_per_s": len(costs) / max(compute, dispatch),
            "ceiling_units_per_s": 1.0 / task_overhead, "wall_s": wall, "speed_up_vs_serial": total / wall}


ASSUMPTIONS = ("each unit costs what it cost here on a one-thread Ray worker, one unit at a time; units "
               "are independent, so a unit runs on any free CPU; the driver's per-task overhead (measured "
               "here as the inverse of Ray's no-op task throughput) serialises dispatch, which caps units/s; "
               "Ray's start-up is the one measured here (a cluster's job start is of the same order); no "
               "network, memory or object-store limits; wall = start-up + max(longest unit, total / CPUs, "
               "units x overhead)")


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The scale-out measurement's command (see the module docstring)."""
    return guarded("python -m benchmarks.speed.scale_out", lambda: _main(argv))


def _main(argv: Sequence[str] | None) -> dict[str, Any]:
    parser = Parser(prog="python -m benchmarks.speed.scale_out", description=__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=count(1), default=available_cpus(), help="CPUs for Ray (default: all)")
    parser.add_argument("--limit-roads", nargs="+", default=["iso-C-72", "bump-50mm"])
    parser.add_argument("--limit-seeds", type=count(1), default=2)
    parser.add_argument("--limit-duration", type=positive_float, default=2.0, help="road length of the solves [s]")
    parser.add_argument("--no-limit", action="store_true", help="skip the limit's solves")
    parser.add_argument("--out", type=Path, default=RUNS / "ray_speed")
    args = parser.parse_args(argv)
    on_ray = Execution(backend="ray")
    record: dict[str, Any] = {"workers": args.workers}

    # Ray's own overheads, on an empty local Ray
    start = time.perf_counter()
    connect(None, args.workers)
    run_units(_noop, [0], on_ray)
    record["ray_startup_s"] = time.perf_counter() - start
    n_noop = 2000
    elapsed, _ = _timed(lambda: run_units(_noop, range(n_noop), on_ray))
    record["ray_task_overhead_s"] = elapsed / n_noop
    record["ray_shutdown_s"], _ = _timed(disconnect)

    # the full suite
    _suite(None)  # warm this process (imports, compiled kernels, the agent's files)
    rows = []
    for unit_roads in (None, 1):
        serial_s, serial = _timed(lambda: _suite(unit_roads))
        cold_s, cold = _timed(lambda: _suite(unit_roads, Execution(backend="ray", workers=args.workers)))
        connect(None, args.workers)
        run_units(_noop, [0], on_ray)  # a running Ray with started workers, as on a cluster
        warm_s, warm = _timed(lambda: _suite(unit_roads, on_ray))
        disconnect()
        if not (_same(serial, cold) and _same(serial, warm)):
            raise RuntimeError("the Ray backend's results differ from the serial ones")
        rows.append({"unit_roads": unit_roads, "serial_s": serial_s, "ray_started_here_s": cold_s,
                     "ray_running_s": warm_s})
        print(f"full suite, unit_roads={unit_roads}: serial {serial_s:.1f} s, Ray started here {cold_s:.1f} s, "
              f"Ray running {warm_s:.1f} s")
    record["suite"] = rows
    # Ray's tasks run with one thread (OMP_NUM_THREADS=1): the serial run with torch held to one
    # thread too, since the SB3 agent's network is the one multithreaded part
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    record["serial_torch_one_thread_s"], _ = _timed(lambda: _suite(None))
    torch.set_num_threads(threads)
    record["torch_default_threads"] = threads
    print(f"full suite, serial with torch on one thread: {record['serial_torch_one_thread_s']:.1f} s")

    # per-unit costs and the projection
    costs = {"policy": _unit_costs(None), "policy_x_road": _unit_costs(1)}
    record["unit_costs_s"] = {k: {"n": len(v), "mean": float(np.mean(v)), "max": float(np.max(v)),
                                  "total": float(np.sum(v))} for k, v in costs.items()}
    record["projection"] = {k: [project(v, record["ray_task_overhead_s"], record["ray_startup_s"], cpus)
                                for cpus in (args.workers, 8, 64, 512)] for k, v in costs.items()}
    record["assumptions"] = ASSUMPTIONS

    if not args.no_limit:
        record["limit"] = _limit(args)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "ray_speed.json", record)
    text = _report(record)
    write_atomic(args.out / "ray_speed.md", text)
    print(text)
    return record


def _limit(args: argparse.Namespace) -> dict[str, Any]:
    """The limit's solves of ``--limit-roads`` serial, over processes and on Ray (fresh caches)."""
    indices = [suite_index(name) for name in args.limit_roads]
    units = suite_units([ROAD_SUITE[i] for i in indices], indices, args.limit_seeds, args.limit_duration)
    out: dict[str, Any] = {"roads": args.limit_roads, "seeds": args.limit_seeds, "duration_s": args.limit_duration}
    values = {}
    for name, execution in (("serial", Execution(workers=1)), ("processes", Execution(workers=args.workers)),
                            ("ray", Execution(backend="ray", workers=args.workers))):
        with tempfile.TemporaryDirectory() as folder:
            elapsed, (solutions, figures) = _timed(lambda: solve_limits(units, LimitCache(folder), execution))
        out[f"{name}_s"] = elapsed
        out["solves"] = figures["solved"]
        values[name] = [s.value for s in solutions]
        print(f"limit, {figures['solved']} solves: {name} {elapsed:.1f} s")
    if not values["serial"] == values["processes"] == values["ray"]:
        raise RuntimeError("the limit's solutions differ between backends")
    return out


def _report(record: dict[str, Any]) -> str:
    lines = [f"# Ray backend vs serial ({record['workers']} CPUs)", "",
             f"Ray start-up (init to the first task's result): {record['ray_startup_s']:.2f} s; shut-down "
             f"{record['ray_shutdown_s']:.2f} s; per-task overhead {1e3 * record['ray_task_overhead_s']:.2f} ms "
             f"({1 / record['ray_task_overhead_s']:.0f} no-op units/s).", "",
             "## Full suite (19 roads x 5 seeds, every default policy, 10 s)", ""]
    lines.append(markdown_table(
        ["units", "serial [s]", "Ray started by the run [s]", "speed-up", "Ray already running [s]", "speed-up"],
        [["one per policy" if r["unit_roads"] is None else "one per policy x road", f"{r['serial_s']:.1f}",
          f"{r['ray_started_here_s']:.1f}", f"{r['serial_s'] / r['ray_started_here_s']:.2f} x",
          f"{r['ray_running_s']:.1f}", f"{r['serial_s'] / r['ray_running_s']:.2f} x"] for r in record["suite"]]))
    lines += ["", f"Serial with torch on one thread (Ray's tasks run with one; torch's default here is "
                  f"{record['torch_default_threads']}): {record['serial_torch_one_thread_s']:.1f} s."]
    if "limit" in record:
        lim = record["limit"]
        lines += ["", f"## The limit's solves ({lim['solves']} solves, {lim['duration_s']:g} s roads)", "",
                  markdown_table(["serial [s]", "local processes [s]", "Ray [s]", "Ray speed-up"],
                                 [[f"{lim['serial_s']:.1f}", f"{lim['processes_s']:.1f}", f"{lim['ray_s']:.1f}",
                                   f"{lim['serial_s'] / lim['ray_s']:.2f} x"]])]
    lines += ["", "## Projected scaling", "", f"Assumptions: {record['assumptions']}.", ""]
    rows = []
    for split, projections in record["projection"].items():
        cost = record["unit_costs_s"][split]
        for p in projections:
            rows.append([split.replace("_", " "), f"{cost['n']} units, mean {cost['mean']:.2f} s, max {cost['max']:.2f} s",
                         p["cpus"], f"{p['units_per_s']:.1f}", f"{p['wall_s']:.1f}", f"{p['speed_up_vs_serial']:.1f} x"])
    lines.append(markdown_table(["unit", "measured cost", "CPUs", "units/s", "full suite [s]", "vs serial"], rows))
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
