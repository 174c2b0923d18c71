"""One execution layer for independent work units: a serial backend and a Ray backend.

A *unit* is a picklable, self-contained piece of work (a road case x policy of the benchmark, a
tuning point, a bound on one road) that carries its own seeds, so its result does not depend on
where or in which order it runs. :func:`run_units` maps a module-level function over units and
returns the results in input order:

* ``backend="serial"`` (the default) runs them in this process and never imports Ray;
* ``backend="processes"`` runs them over ``num_cpus`` fresh local processes (spawn, one
  BLAS/OpenMP thread each), for long units on one machine without Ray;
* ``backend="ray"`` runs one Ray task per unit: on the cluster at ``ray_address`` (``ray start
  --head`` prints it), else on a Ray started here with this machine's cores (or ``num_cpus``), or
  on the Ray this process is already connected to. A task whose worker process dies is re-run
  (``max_retries``); an exception raised by a unit is not retried and stops the run.

With a :class:`UnitStore` every finished unit is written to disk as it arrives, under a key of
its specification and the code and package versions (:func:`unit_key`); a rerun (after a crash,
Ctrl-C or a killed driver) loads those and computes only the missing units, so no unit is
computed twice and the final results are the same as an undisturbed run's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import tempfile
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

__all__ = ["BACKENDS", "EXECUTION_DESTS", "run_units", "available_cpus", "init_ray", "UnitStore", "unit_key",
           "code_fingerprint", "add_execution_arguments", "execution_options", "require_ray"]

BACKENDS = ("serial", "processes", "ray")
U = TypeVar("U")
R = TypeVar("R")
#: Packages whose source decides the numbers, hashed into every unit key.
_SOURCE_PACKAGES = ("mr_suspension_env", "controllers", "benchmarks")
#: Installed distributions whose versions decide the numbers, also hashed into the keys.
_VERSIONED = ("numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch", "casadi")


def require_ray() -> Any:
    """Import and return ``ray``, or stop with the install command that brings it."""
    try:
        import ray
    except ImportError as error:
        raise SystemExit("the ray backend needs Ray: pip install 'mr-suspension-env[ray]' "
                         "(or pip install 'ray[tune]>=2.40')") from error
    return ray


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A hash of this checkout's Python sources and of the installed versions that shape the
    numbers, so that a stored unit is reused only by the code that computed it."""
    from importlib import metadata

    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    for package in _SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    for name in _VERSIONED:
        try:
            version = metadata.version(name)
        except metadata.PackageNotFoundError:
            version = "-"
        digest.update(f"{name}={version};".encode())
    return digest.hexdigest()


def unit_key(label: str, spec: Mapping[str, Any]) -> str:
    """A file-name key for a unit: a readable ``label`` and a hash of its JSON ``spec`` (everything
    its result depends on) and of :func:`code_fingerprint`."""
    text = json.dumps(spec, sort_keys=True, default=str, allow_nan=True)
    digest = hashlib.sha256(f"{code_fingerprint()}\n{text}".encode()).hexdigest()[:16]
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", label).strip("_") or "unit"
    return f"{safe}--{digest}"


class UnitStore:
    """Finished units of a run, one ``<key>.npz`` file each in ``folder`` (written atomically).

    A unit's result must be a mapping of names to arrays (or numbers); it is stored exactly,
    dtype included, with ``allow_pickle=False``, and loaded back as a dict of arrays.
    """

    def __init__(self, folder: Path | str) -> None:
        self.folder = Path(folder)
        self.loaded = 0  # units loaded instead of computed, over this store's life


    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The stored result of ``key``, or None if it is not (completely) stored."""
        path = self.path(key)
        if not path.is_file():
            return None
        with np.load(path, allow_pickle=False) as data:
            result = {name: data[name] for name in data.files}
        self.loaded += 1
        return result

    def prune(self, keep: Sequence[str]) -> int:
        """Delete the stored units not in ``keep`` (those of other runs or older code); how many."""
        keep_names = {f"{key}.npz" for key in keep}
        stale = [path for path in self.folder.glob("*.npz") if path.name not in keep_names]
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def save(self, key: str, result: Mapping[str, Any]) -> None:
        if not isinstance(result, Mapping):
            raise TypeError(f"a stored unit's result must be a mapping of arrays, got {type(result).__name__}")
        arrays = {name: np.asarray(value) for name, value in result.items()}
        pickled = sorted(name for name, value in arrays.items() if value.dtype == object)
        if pickled:
            raise TypeError(f"cannot store object arrays {pickled} without pickle; convert them "
                            "(e.g. strings with .astype(str))")
        self.folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{key}.", suffix=".part", dir=self.folder)
        try:
            with os.fdopen(fd, "wb") as handle:
                np.savez(handle, **arrays)
            os.replace(tmp, self.path(key))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _progress_bar(total: int, initial: int, desc: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="unit", disable=not enabled)


def run_units(fn: Callable[[U], R], units: Sequence[U], *, backend: str = "serial",
              ray_address: str | None = None, num_cpus: int | None = None, progress: bool = False,
              desc: str = "units", store: UnitStore | None = None, keys: Sequence[str] | None = None,
              max_retries: int = 3, first: Sequence[int] = ()) -> list[R]:
    """``[fn(unit) for unit in units]`` on ``backend``, in input order.

    ``fn`` must be a module-level function (Ray workers import it by name). With ``store`` and
    ``keys`` (one per unit), stored units are loaded instead of run and every finished unit is
    stored as it arrives. ``progress`` shows a bar of units done / total (stored ones included).
    ``num_cpus`` is the number of processes (processes backend) or caps a Ray started here
    (default: the CPUs this process may use); it cannot be combined with ``ray_address``, whose
    cluster has its own.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {list(BACKENDS)}")
    if backend != "ray" and ray_address is not None:
        raise ValueError("a Ray address needs the ray backend (--backend ray)")
    if num_cpus is not None and num_cpus < 1:
        raise ValueError(f"num_cpus must be >= 1, got {num_cpus}")
    if ray_address is not None and num_cpus is not None:
        raise ValueError("num_cpus sets up a local Ray; a cluster at ray_address has its own CPUs")
    if max_retries < 0:
        raise ValueError(f"max_retries must be >= 0, got {max_retries}")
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
        stored = store.load(keys[i]) if store is not None else None
        if stored is None:
            pending.append(i)
        else:
            results[i] = stored
    bar = _progress_bar(len(units), len(units) - len(pending), desc, progress)

    def finished(i: int, result: Any) -> None:
        if store is not None:
            store.save(keys[i], result)
        results[i] = result
        bar.update(1)

    try:
        if backend == "serial":
            for i in pending:
                finished(i, fn(units[i]))
        elif backend == "processes" and pending:
            _run_on_processes(fn, units, pending, finished, num_cpus or available_cpus())
        elif pending:
            _run_on_ray(fn, units, pending, finished, ray_address, num_cpus, max_retries)
    finally:
        bar.close()
    return results


def available_cpus() -> int:
    """The CPUs this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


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
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)),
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


def init_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Connect this process to Ray unless it is: to the cluster at ``address``, else to a new
    local Ray with ``num_cpus`` (default: all), never to another local Ray that happens to be
    running. Whether Ray was started here (then the caller shuts it down)."""
    ray = require_ray()
    if ray.is_initialized():
        return False
    if address is not None and num_cpus is not None:
        raise ValueError("num_cpus sets up a local Ray; a cluster at an address has its own CPUs")
    ray.init(address=address or "local", num_cpus=num_cpus, include_dashboard=False, logging_level="warning")
    return True


def _apply(fn: Callable[[Any], Any], unit: Any) -> Any:
    """The Ray task of every unit: ``fn(unit)``."""
    return fn(unit)


def _run_on_ray(fn: Callable[[Any], Any], units: Sequence[Any], pending: Sequence[int],
                finished: Callable[[int, Any], None], address: str | None, num_cpus: int | None,
                max_retries: int) -> None:
    """One Ray task per pending unit; ``finished(i, result)`` as each arrives (any order)."""
    ray = require_ray()
    started_here = init_ray(address, num_cpus)
    try:
        # any picklable callable (a partial too): shipped once, applied by a module-level task
        task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_apply)
        fn_ref = ray.put(fn)
        refs = {task.remote(fn_ref, units[i]): i for i in pending}
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    i = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayTaskError as error:
                        raise error.as_instanceof_cause() from None
                    finished(i, result)
        finally:
            for ref in refs:  # an error or Ctrl-C: do not leave the rest running on the cluster
                ray.cancel(ref, force=True)
    finally:
        if started_here:
            ray.shutdown()


def add_execution_arguments(parser: argparse.ArgumentParser, workers: bool = True) -> None:
    """``--backend {serial,ray}``, ``--ray-address`` and (unless the parser has its own)
    ``--workers`` for a command's units."""
    group = parser.add_argument_group("execution (the results do not depend on these)")
    group.add_argument("--backend", choices=("serial", "ray"), default="serial",
                       help="run the independent units here one by one (default) or as Ray tasks")
    group.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                       help="join the Ray cluster there (`ray start --head` prints it; 'auto' finds "
                            "a local one); default: start Ray here with this machine's cores")
    if workers:
        group.add_argument("--workers", type=int, default=None, metavar="N",
                           help="CPUs of a Ray started here (default: all)")


#: The argparse dests of add_execution_arguments: they change where units run, not the results.
EXECUTION_DESTS = ("backend", "ray_address", "workers")


def execution_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    """The ``run_units`` keywords of parsed execution arguments (``--workers``: the CPUs of a
    Ray started here); a bad combination stops with the fix named."""
    workers = getattr(args, "workers", None)
    if args.backend == "serial" and args.ray_address is not None:
        parser.error("--ray-address needs --backend ray")
    if workers is not None and workers < 1:
        parser.error(f"--workers must be >= 1, got {workers}")
    if args.backend == "serial":
        return {"backend": "serial"}
    require_ray()
    return {"backend": "ray", "ray_address": args.ray_address,
            "num_cpus": workers if args.ray_address is None else None}
