"""What every command line of the project shares: one-line errors, validated flag types, guards.

* :class:`Parser` is ``argparse.ArgumentParser`` whose errors are one line,
  ``<prog>: error: <what was wrong and the fix>``, and exit status 2 (no usage dump);
* the flag types check their value at parse time with the project's validators
  (:mod:`mr_suspension_env.validation`), so ``--seeds 0`` or ``--gamma 1.5`` never reach a run;
* :func:`check_output_folder` refuses an ``--out`` that is a file or cannot be written;
* :func:`guarded` turns the errors a user's input causes later (:class:`UsageError` and its
  kinds: a folder in use, an unreachable cluster; a malformed agent file; a size that cannot fit)
  into the same one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from controllers.agents import AgentFileError
from mr_suspension_env.memory import AllocationRefused
from mr_suspension_env.validation import check_count, check_nonnegative, check_positive, check_real

__all__ = ["Parser", "UsageError", "count", "positive_float", "finite_float", "nonnegative_float", "fraction", "names",
           "json_object", "boolean", "check_output_folder", "guarded", "check_distinct", "explicit_dests",
           "seed_list"]


class UsageError(Exception):
    """A mistake in a command's input, found after parsing; its message is the whole story."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit 2 (module docstring)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(text: str, kind: type) -> Any:
    try:
        value = kind(text)
    except ValueError:
        what = "a whole number" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    return value


def _checked(check: Callable[..., Any], text: str, kind: type, **bounds: Any) -> Any:
    try:
        return check("the value", _number(text, kind), **bounds)
    except (TypeError, ValueError) as error:
        raise argparse.ArgumentTypeError(str(error).replace("the value ", "")) from None


def count(minimum: int = 1) -> Callable[[str], int]:
    """An argparse type: a whole number >= ``minimum``."""
    def parse(text: str) -> int:
        return _checked(check_count, text, int, minimum=minimum)
    parse.__name__ = f"count>={minimum}"
    return parse


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    return _checked(check_positive, text, float)


def finite_float(text: str) -> float:
    """An argparse type: a finite number."""
    return _checked(check_real, text, float)


def nonnegative_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    return _checked(check_nonnegative, text, float)


def fraction(text: str) -> float:
    """An argparse type: a number in (0, 1] (a discount factor, a share)."""
    value = _checked(check_real, text, float, high=1.0)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {text}")
    return value


def names(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated names, none repeated."""
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    check_distinct("names", items, error=argparse.ArgumentTypeError)
    return items


def seed_list(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated whole numbers >= 0, none repeated (run seeds)."""
    seeds = []
    for part in (s.strip() for s in text.split(",")):
        if part:
            seeds.append(_checked(check_count, part, int, minimum=0))
    if not seeds:
        raise argparse.ArgumentTypeError(f"expected comma-separated run seeds, e.g. 0,1,2; got {text!r}")
    check_distinct("seeds", seeds, error=argparse.ArgumentTypeError)
    return tuple(seeds)


def json_object(text: str) -> dict[str, Any]:
    """An argparse type: a JSON object."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"expected a JSON object, e.g. '{{\"action\": \"force\"}}': {error}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def boolean(text: str) -> bool:
    """An argparse type: true/false (also 1/0, yes/no, on/off)."""
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def check_distinct(what: str, values: Sequence[Any], error: type[Exception] = UsageError) -> None:
    """``error`` naming the repeated entries of ``values`` if any."""
    repeated = sorted({str(v) for v in values if list(values).count(v) > 1})
    if repeated:
        raise error(f"{what} repeat {repeated}: give each once")


def check_output_folder(path: Path, flag: str = "--out") -> Path:
    """``path`` if it can be an output folder: not a file, and writable (created if missing)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{flag} {path} is a file, not a folder: choose a folder")
    existing = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {path} cannot be written ({existing} is not a writable folder): choose "
                         "another folder")
    return path


def guarded(prog: str, main: Callable[[], Any]) -> Any:
    """``main()``, with the errors of a user's input as one line on stderr and exit 2."""
    try:
        return main()
    except (UsageError, AgentFileError, AllocationRefused) as error:
        message = str(error).strip() or type(error).__name__
        print(f"{prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2) from None


def explicit_dests(parser: argparse.ArgumentParser, argv: Sequence[str]) -> set[str]:
    """The argparse dests that ``argv`` sets explicitly (not left at their defaults)."""
    saved = [(action, action.default) for action in parser._actions]
    for action, _ in saved:
        action.default = argparse.SUPPRESS
    try:
        return set(vars(parser.parse_args(list(argv))))
    finally:
        for action, default in saved:
            action.default = default
