"""Finished units on disk, keyed by content, and the lock that keeps one run per folder.

A :class:`UnitStore` keeps one ``<key>.npz`` per finished unit, its key (:func:`unit_key`: the
unit's specification and a fingerprint of the code and package versions) stored inside it. A
file is written to a temporary name, flushed to disk (fsync) and renamed, so a crash leaves
either the whole file or none. On load a file that does not open (zero bytes, truncated, a
failed CRC) or that holds another key is reported with its path, moved aside as
``<name>.corrupt`` and treated as missing, so the unit is computed again.

A :class:`RunLock` is an exclusive lock on ``<folder>/.lock`` (``fcntl.flock``, released by the
kernel when its holder exits, even on SIGKILL): a second run into the same folder is refused
with the holder's pid, instead of mixing its files with the first's.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from benchmarks.cli import UsageError
from benchmarks.reporting import fsync_replace

__all__ = ["UnitStore", "unit_key", "code_fingerprint", "RunLock", "FolderInUse"]

#: Packages whose source decides the numbers, hashed into every unit key.
_SOURCE_PACKAGES = ("mr_suspension_env", "controllers", "benchmarks")
#: Installed distributions whose versions decide the numbers, also hashed into the keys.
_VERSIONED = ("numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch", "casadi")
#: The entry of a stored unit that holds its key.
KEY_ENTRY = "__unit_key__"


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A hash of this checkout's Python sources and of the installed versions that shape the
    numbers, so that a stored unit is reused only by the code that computed it."""
    from importlib import metadata

    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[2]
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
    """Finished units of a run, one ``<key>.npz`` file each in ``folder`` (module docstring).

    A unit's result must be a mapping of names to arrays (or numbers); it is stored exactly,
    dtype included, with ``allow_pickle=False``, and loaded back as a dict of arrays.
    """

    def __init__(self, folder: Path | str) -> None:
        self.folder = Path(folder)
        self.loaded = 0  # units loaded instead of computed, over this store's life
        self.quarantined: list[Path] = []  # corrupt files moved aside

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def has(self, key: str) -> bool:
        """Whether ``key`` has a file (not yet checked: see ``load``)."""
        return self.path(key).is_file()

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The stored result of ``key``, or None if it is not stored or its file is corrupt or
        holds another key (then the file is moved aside and reported on stderr)."""
        path = self.path(key)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                result = {name: data[name] for name in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
            self._quarantine(path, f"does not load ({type(error).__name__}: {error})")
            return None
        stored = result.pop(KEY_ENTRY, None)
        if stored is None or str(stored) != key:
            self._quarantine(path, f"holds the unit {str(stored)!r}, not {key!r}" if stored is not None
                             else "records no unit key")
            return None
        self.loaded += 1
        return result

    def _quarantine(self, path: Path, why: str) -> None:
        aside = path.with_name(path.name + ".corrupt")
        os.replace(path, aside)
        self.quarantined.append(aside)
        print(f"stored unit {path} {why}: moved to {aside.name}, computing it again", file=sys.stderr)

    def prune(self, keep: Sequence[str]) -> int:
        """Delete the stored units not in ``keep`` (those of earlier runs or older code); how many."""
        keep_names = {f"{key}.npz" for key in keep}
        stale = [path for path in self.folder.glob("*.npz") if path.name not in keep_names]
        for path in stale:
            path.unlink(missing_ok=True)
        return len(stale)

    def save(self, key: str, result: Mapping[str, Any]) -> None:
        if not isinstance(result, Mapping):
            raise TypeError(f"a stored unit's result must be a mapping of arrays, got {type(result).__name__}")
        arrays = {name: np.asarray(value) for name, value in result.items()}
        if KEY_ENTRY in arrays:
            raise ValueError(f"a unit's result may not have an entry named {KEY_ENTRY!r}")
        pickled = sorted(name for name, value in arrays.items() if value.dtype == object)
        if pickled:
            raise TypeError(f"cannot store object arrays {pickled} without pickle; convert them "
                            "(e.g. strings with .astype(str))")
        arrays[KEY_ENTRY] = np.array(key)
        self.folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{key}.", suffix=".part", dir=self.folder)
        try:
            with os.fdopen(fd, "wb") as handle:
                np.savez(handle, **arrays)
                handle.flush()
                os.fsync(handle.fileno())
            fsync_replace(tmp, self.path(key))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


class FolderInUse(UsageError):
    """Another run holds the folder's lock."""


class RunLock:
    """An exclusive lock on ``folder`` for the life of a run (module docstring); a context manager.

    Entering creates the folder if needed and raises :class:`FolderInUse` naming the holder's
    pid if another process holds it.
    """

    NAME = ".lock"

    def __init__(self, folder: Path | str, what: str = "run") -> None:
        self.folder = Path(folder)
        self.what = what
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        import fcntl

        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / self.NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise FolderInUse(f"{self.folder} is in use by another {self.what} (pid {holder}); wait for it "
                              "to finish or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.release()

    def release(self) -> None:
        if self._fd is not None:
            import fcntl

            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None
