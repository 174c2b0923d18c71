"""One dispatcher for independent work units, on one validated ``Execution``.

A *unit* is a picklable, self-contained piece of work (a policy on a block of roads, a tuning
point, a bound on one road realisation) that carries its own seeds, so its result does not
depend on where or in which order it runs. :func:`run_units` maps a module-level function over
units and returns the results in input order, on the backend of an :class:`Execution`:

* ``"serial"`` (the default): this process, one unit after the other; units marked ``long``
  (solves of tens of seconds) go over ``workers`` local processes when ``workers`` > 1;
* ``"processes"``: every unit over ``workers`` fresh local processes (spawn, one BLAS/OpenMP
  thread each);
* ``"ray"``: one Ray task per unit, on the cluster at ``ray_address`` or on a Ray started here
  with ``workers`` CPUs (:mod:`benchmarks.execution.ray_backend`). A task whose worker process
  dies is re-run (``max_retries``); an exception raised by a unit stops the run.

With a :class:`~benchmarks.execution.store.UnitStore` every finished unit is written to disk as
it arrives; a rerun (after a crash, Ctrl-C or a killed driver) loads those and computes only the
missing units, so the final results are those of an undisturbed run.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from benchmarks.execution.ray_backend import RayUnavailable, check_reachable, require_ray, run_on_ray
from benchmarks.execution.store import UnitStore
from benchmarks.execution.worker import die_with_driver
from benchmarks.cli import count, positive_float

__all__ = ["BACKENDS", "Execution", "run_units", "available_cpus", "add_execution_arguments",
           "EXECUTION_DESTS"]

BACKENDS = ("serial", "processes", "ray")
#: A Ray address: auto (the cluster on this machine), HOST:PORT or ray://HOST:PORT (Ray Client).
_ADDRESS = re.compile(r"auto|(ray://)?[A-Za-z0-9_.\-\[\]:]+:[0-9]{1,5}")
U = TypeVar("U")
R = TypeVar("R")


def available_cpus() -> int:
    """The CPUs this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@dataclass(frozen=True)
class Execution:
    """Where units run (module docstring); validated once, read only by :func:`run_units`.

    ``workers``: the processes of the processes backend and of a serial run's long units, or
    the CPUs of a Ray started here (None: the CPUs available); not with ``ray_address``, whose
    cluster has its own. ``ray_timeout`` [s] bounds connecting to Ray.
    """

    backend: str = "serial"
    workers: int | None = None
    ray_address: str | None = None
    ray_timeout: float = 30.0
    max_retries: int = 3

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; choose from {list(BACKENDS)}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise ValueError(f"workers must be an int >= 1 (or None: the CPUs available), got {self.workers!r}")
        if self.ray_address is not None:
            if not _ADDRESS.fullmatch(str(self.ray_address)):
                raise ValueError(f"--ray-address must be HOST:PORT (what `ray start --head` prints), ray://HOST:PORT "
                                 f"or auto, got {self.ray_address!r}")
            if self.backend != "ray":
                raise ValueError("a Ray address needs the ray backend (--backend ray)")
            if self.workers is not None:
                raise ValueError("workers sets the CPUs of a Ray started here; a cluster at the Ray address "
                                 "has its own CPUs (drop --workers)")
        if not (isinstance(self.ray_timeout, (int, float)) and math.isfinite(self.ray_timeout)
                and self.ray_timeout > 0):
            raise ValueError(f"ray_timeout must be a finite number of seconds > 0, got {self.ray_timeout!r}")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise ValueError(f"max_retries must be an int >= 0, got {self.max_retries!r}")
        if self.backend == "ray":
            require_ray()

    @property
    def processes(self) -> int:
        """The local processes of this execution (``workers``, else the CPUs available)."""
        return self.workers if self.workers is not None else available_cpus()

    @property
    def location(self) -> str:
        """Where the units run, for a run's note."""
        if self.backend == "ray":
            return f"Ray at {self.ray_address}" if self.ray_address else f"a Ray started here ({self.processes} CPUs)"
        return "this process" if self.backend == "serial" else f"{self.processes} local processes"


def run_units(fn: Callable[[U], R], units: Sequence[U], execution: Execution = Execution(), *,
              long: bool = False, progress: bool = False, desc: str = "units",
              store: UnitStore | None = None, keys: Sequence[str] | None = None,
              first: Sequence[int] = ()) -> list[R]:
    """``[fn(unit) for unit in units]`` on ``execution``, in input order.

    ``fn`` must be a module-level function (workers import it by name). ``long``: the units
    take tens of seconds each (a serial execution spreads them over its ``workers`` processes).
    With ``store`` and ``keys`` (one per unit), stored units are loaded instead of run and every
    finished unit is stored as it arrives. ``first``: indices to start before the others.
    ``progress`` shows a bar of units done / total (stored ones included).
    """
    if not isinstance(execution, Execution):
        raise TypeError(f"execution must be an Execution, got {type(execution).__name__}")
    units = list(units)
    if (store is None) != (keys is None):
        raise ValueError("store and keys go together (one key per unit)")
    if keys is not None:
        keys = list(keys)
        if len(keys) != len(units) or len(set(keys)) != len(keys):
            raise ValueError(f"need {len(units)} distinct keys, one per unit, got {len(keys)} "
                             f"({len(set(keys))} distinct)")
    results: list[Any] = [None] * len(units)
    pending = []
    early = [i for i in dict.fromkeys(first) if 0 <= i < len(units)]
    rest = set(range(len(units))) - set(early)
    for i in [*early, *sorted(rest)]:
        stored = store.load(keys[i]) if store is not None and keys is not None else None
        if stored is None:
            pending.append(i)
        else:
            results[i] = stored
    from tqdm import tqdm

    bar = tqdm(total=len(units), initial=len(units) - len(pending), desc=desc, unit="unit", disable=not progress)

    def finished(i: int, result: Any) -> None:
        if store is not None and keys is not None:
            store.save(keys[i], result)
        results[i] = result
        bar.update(1)

    backend = execution.backend
    if backend == "serial" and long and execution.processes > 1 and len(pending) > 1:
        backend = "processes"
    try:
        if backend == "serial":
            for i in pending:
                finished(i, fn(units[i]))
        elif backend == "processes" and pending:
            _run_on_processes(fn, units, pending, finished, execution.processes)
        elif pending:
            run_on_ray(fn, units, pending, finished, execution.ray_address,
                       None if execution.ray_address else execution.workers, execution.max_retries,
                       execution.ray_timeout)
    finally:
        bar.close()
    return results


def _run_on_processes(fn: Callable[[Any], Any], units: Sequence[Any], pending: Sequence[int],
                      finished: Callable[[int, Any], None], workers: int) -> None:
    """The pending units over ``workers`` spawned processes; ``finished(i, result)`` as each
    arrives. The workers inherit one BLAS/OpenMP thread each."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    threads = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {name: os.environ.get(name) for name in threads}
    os.environ.update({name: "1" for name in threads})
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)), initializer=die_with_driver,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(fn, units[i]): i for i in pending}
            try:
                while futures:
                    done, _ = wait(list(futures), return_when=FIRST_COMPLETED)
                    for future in done:
                        finished(futures.pop(future), future.result())
            finally:
                for future in futures:
                    future.cancel()
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


#: The argparse dests of add_execution_arguments: they change where units run, not the results.
EXECUTION_DESTS = ("backend", "ray_address", "workers", "ray_timeout")


def add_execution_arguments(parser: argparse.ArgumentParser, *, workers_help: str | None = None) -> None:
    """``--backend``, ``--workers``, ``--ray-address`` and ``--ray-timeout`` on a command's parser;
    :func:`execution_from_args` turns them into one validated :class:`Execution`."""

    group = parser.add_argument_group("execution (the results do not depend on these)")
    group.add_argument("--backend", choices=BACKENDS, default="serial",
                       help="serial: here, long units over --workers processes (default); processes: every "
                            "unit over --workers processes; ray: one Ray task per unit")
    group.add_argument("--workers", type=count(1), default=None, metavar="N",
                       help=workers_help or f"local processes, or the CPUs of a Ray started here (default: the "
                                            f"CPUs available, {available_cpus()})")
    group.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                       help="join the Ray cluster there (`ray start --head` prints it; 'auto' finds a "
                            "local one); default: start Ray here")
    group.add_argument("--ray-timeout", type=positive_float, default=30.0, metavar="S",
                       help="give up connecting to Ray after S seconds (default 30)")


def execution_from_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> Execution:
    """The :class:`Execution` of parsed execution arguments; a bad combination is one line, exit 2."""
    try:
        execution = Execution(backend=args.backend, workers=args.workers, ray_address=args.ray_address,
                              ray_timeout=args.ray_timeout)
        if execution.ray_address not in (None, "auto"):
            check_reachable(execution.ray_address, execution.ray_timeout)  # before any work is done
    except (ValueError, RayUnavailable) as error:
        parser.error(str(error))
    return execution
