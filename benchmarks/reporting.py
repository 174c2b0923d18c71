"""Writing benchmark results: output folders, atomic files, Markdown tables, CSV/JSON, provenance.

Every benchmark command writes to the untracked ``runs/<name>/`` by default, so that running it
never changes the repository; only ``--update-reference`` (with the default options) rewrites the
committed reference results ``results/<name>/``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import platform
import sys
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["write_atomic", "fsync_replace", "write_csv", "write_json", "markdown_table", "interval_text", "provenance",
           "add_output_arguments", "output_folder", "display_path", "REPOSITORY", "RUNS"]

#: The repository checkout these modules belong to (its ``results/`` holds the reference results).
REPOSITORY = Path(__file__).resolve().parent.parent
#: Default parent of every command's output folder, relative to the working directory (untracked).
RUNS = Path("runs")


def add_output_arguments(parser: argparse.ArgumentParser, name: str, reference: str | None = None) -> None:
    """Add ``--out`` (default ``runs/<name>``) and ``--update-reference`` (rewrite the committed
    ``reference``, by default ``results/<name>``) to ``parser``."""
    reference = reference or f"results/{name}"
    parser.add_argument("--out", type=Path, default=None,
                        help=f"output folder (default {RUNS.as_posix()}/{name}/, untracked)")
    parser.add_argument("--update-reference", action="store_true",
                        help=f"write the committed reference {reference}/ instead (default options only)")


def output_folder(parser: argparse.ArgumentParser, args: argparse.Namespace, name: str, *,
                  reference: str | None = None, ignore: Iterable[str] = ()) -> Path:
    """The output folder of a parsed command line: ``--out``, else ``runs/<name>``; with
    ``--update-reference`` the repository's ``reference`` (default ``results/<name>``), refused
    (``parser.error``: one line, exit 2) unless every option but those in ``ignore`` (argparse
    dests) is at its default, so that the committed reference always comes from the reference
    configuration."""
    if not args.update_reference:
        return args.out if args.out is not None else RUNS / name
    reference = reference or f"results/{name}"
    defaults = vars(parser.parse_args([]))
    skip = {"update_reference", *ignore}
    changed = [key for key, value in vars(args).items() if key not in skip and value != defaults.get(key)]
    if changed:
        options = ", ".join("--" + key.replace("_", "-") for key in changed)
        parser.error(f"--update-reference rewrites the committed {reference}/, which comes from the default "
                     f"options only; drop {options}")
    if not (REPOSITORY / "pyproject.toml").is_file():
        parser.error(f"--update-reference needs a checkout of the repository (no pyproject.toml in {REPOSITORY})")
    return REPOSITORY / reference


def display_path(path: Path) -> str:
    """``path`` relative to the repository when inside it (no machine paths in committed files)."""
    try:
        return Path(path).resolve().relative_to(REPOSITORY).as_posix()
    except ValueError:
        return Path(path).as_posix()


def fsync_replace(tmp: str | Path, path: Path) -> None:
    """Rename the written, closed file ``tmp`` onto ``path`` and flush the folder's entry, so
    that after a crash ``path`` holds the old file or the whole new one."""
    os.replace(tmp, path)
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:  # a filesystem whose folders cannot be opened: the rename is all we have
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file, flushed to disk, and a rename, so a
    reader never sees a half-written file and a crash leaves the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": ""})) as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        fsync_replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    write_atomic(path, buffer.getvalue())


def _strict(value: Any) -> Any:
    """``value`` with every float NaN or inf replaced by None (strict JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(item) for item in value]
    return value


def write_json(path: Path, payload: Any) -> None:
    """Strict JSON (NaN and inf written as null), keys sorted, atomically."""
    write_atomic(path, json.dumps(_strict(payload), indent=2, sort_keys=True, allow_nan=False) + "\n")


def interval_text(mean: float, half: float, digits: str = ".3g", half_digits: str = ".2g") -> str:
    """``mean ± half`` (a 95 % confidence half-width); "± 0" where every seed gives the same
    number (a deterministic road), "± n/a" where there is no interval (one seed), "n/a" for no mean."""
    if not math.isfinite(mean):
        return "n/a"
    if not math.isfinite(half):
        return f"{mean:{digits}} ± n/a"
    if half <= 1e-9 * max(abs(mean), 1e-12):
        return f"{mean:{digits}} ± 0"
    return f"{mean:{digits}} ± {half:{half_digits}}"


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def provenance(arguments: dict[str, Any]) -> dict[str, Any]:
    """Versions of the interpreter and the packages that shape the numbers, plus the arguments."""
    from importlib import metadata

    versions = {}
    for package in ("mr-suspension-env", "numpy", "scipy", "numba", "gymnasium", "stable-baselines3", "torch"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {"python": sys.version.split()[0], "platform": platform.platform(), "versions": versions,
            "arguments": arguments}
