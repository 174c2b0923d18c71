"""The output folder of a training run: one run at a time, never over a finished run, resumed only
under the same configuration.

* While a run writes its folder it holds the folder's lock (``RunLock``): a second run into the
  same ``--out`` is refused with the first one's pid.
* A folder that already holds a run (finished, or interrupted with a checkpoint) is refused
  unless ``--resume`` (continue it) or ``--overwrite`` (replace it: only the files a run writes are
  removed); so no new run silently destroys an earlier run's agent.
* ``--resume`` compares the configuration stored in the folder with the one the command line
  asks for and refuses a mismatch, naming each differing field.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from benchmarks.cli import UsageError

__all__ = ["RUN_RECORD", "RUN_CONFIG", "run_state", "prepare", "config_differences", "read_config", "check_resume"]

#: The record every run writes at its end (with its ``status``).
RUN_RECORD = "training.json"
#: The configuration every run writes at its start.
RUN_CONFIG = "config.json"


def run_state(folder: Path, files: Iterable[str]) -> str:
    """"empty" (no run's files), "finished" (its record says so) or "unfinished" (a run's files
    without a finished record: interrupted, stopped at a time limit, or still starting)."""
    present = [name for name in files if (folder / name).exists()]
    if not present:
        return "empty"
    record = folder / RUN_RECORD
    if record.is_file():
        try:
            status = json.loads(record.read_text(encoding="utf-8")).get("status", "finished")
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            status = "unreadable"
        if status == "finished":
            return "finished"
    return "unfinished"


def prepare(folder: Path, files: Iterable[str], *, prog: str, resume: bool, overwrite: bool) -> str:
    """Check (and with ``overwrite`` clear) ``folder`` for a new run or a resumed one; the folder's
    state before (``run_state``: with ``resume`` the caller continues an unfinished run, or a
    finished one further). UsageError naming the folder and the flag that allows it."""
    files = tuple(files)
    if resume and overwrite:
        raise UsageError("--resume continues the run in --out and --overwrite replaces it: give one")
    state = run_state(folder, files)
    if resume:
        return state
    if state != "empty" and not overwrite:
        hint = " or --resume to continue it" if state == "unfinished" else ""
        raise UsageError(f"{folder} holds a{'n' if state == 'unfinished' else ''} {state} {prog} run: pass "
                         f"--overwrite to replace it{hint}, or choose another --out")
    if overwrite:
        for name in files:
            path = folder / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.exists() or path.is_symlink():
                path.unlink()
    return state


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for key in value:
            out.update(_flatten(value[key], f"{prefix}.{key}" if prefix else str(key)))
        return out or {prefix: {}}
    return {prefix: list(value) if isinstance(value, tuple) else value}


def _change(stored: Any, wanted: Any) -> str:
    """"stored -> wanted", or for two lists the entries added (+) and removed (-)."""
    if isinstance(stored, list) and isinstance(wanted, list) and stored and wanted:
        added = [f"+{item}" for item in wanted if item not in stored]
        removed = [f"-{item}" for item in stored if item not in wanted]
        if (added or removed) and [item for item in stored if item in wanted] == [i for i in wanted if i in stored]:
            return " ".join(added + removed)
    return f"{stored!r} -> {wanted!r}"


def config_differences(stored: Mapping[str, Any], wanted: Mapping[str, Any],
                       ignore: Iterable[str] = ()) -> list[str]:
    """The fields (dotted paths) where ``wanted`` differs from ``stored``, as "field: stored ->
    wanted" (for lists of names, the names added and removed)."""
    a, b = _flatten(stored), _flatten(wanted)
    skip = tuple(ignore)
    keys = sorted(set(a) | set(b))
    return [f"{key}: {_change(a.get(key, '(absent)'), b.get(key, '(absent)'))}" for key in keys
            if not key.startswith(skip) and a.get(key, "(absent)") != b.get(key, "(absent)")]


def read_config(folder: Path) -> dict[str, Any]:
    """The configuration stored in ``folder`` (``RUN_CONFIG``); UsageError if there is none."""
    path = folder / RUN_CONFIG
    if not path.is_file():
        raise UsageError(f"--resume: {folder} has no {RUN_CONFIG} (no run was started there)")
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise UsageError(f"--resume: {path} is not valid JSON ({error}); the run cannot be resumed") from None
    if not isinstance(stored, dict):
        raise UsageError(f"--resume: {path} does not hold a configuration object")
    return stored


def check_resume(folder: Path, wanted: Mapping[str, Any], ignore: Iterable[str] = ()) -> dict[str, Any]:
    """The configuration stored in ``folder`` (``read_config``); UsageError naming each field where
    ``wanted`` (the command line's) differs from it, but ``ignore`` (e.g. the total steps, which a
    resumed run may change)."""
    stored = read_config(folder)
    different = config_differences(stored, wanted, ignore)
    if different:
        raise UsageError(f"--resume: the run in {folder} was started with another configuration; give its options "
                         f"(or only --resume --out): {'; '.join(different)}")
    return stored
