"""Where the benchmark's independent units run, and where their results are kept.

``runner``: one validated :class:`Execution` (backend, workers, Ray address and timeout) and the
one dispatcher :func:`run_units`; ``store``: finished units on disk and the per-folder run lock;
``ray_backend``: connecting to Ray within a bounded time.
"""

from benchmarks.execution.ray_backend import RayUnavailable, connect, require_ray
from benchmarks.execution.runner import (BACKENDS, EXECUTION_DESTS, Execution, add_execution_arguments,
                                         available_cpus, execution_from_args, run_units)
from benchmarks.execution.store import FolderInUse, RunLock, UnitStore, code_fingerprint, unit_key

__all__ = ["BACKENDS", "EXECUTION_DESTS", "Execution", "add_execution_arguments", "available_cpus",
           "execution_from_args", "run_units", "RayUnavailable", "connect", "require_ray", "FolderInUse",
           "RunLock", "UnitStore", "code_fingerprint", "unit_key"]
