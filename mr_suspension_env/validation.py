"""Argument checks shared by the whole package, with one error convention.

* ``TypeError`` when the object is of the wrong kind: not a number (a string, None, a bool, a
  complex number, a sequence where one number is expected) or an array of non-real dtype.
* ``ValueError`` when the kind is right but the value is not: NaN or inf, out of range, wrong
  shape, a ragged nested sequence.

Every message names the argument, states what it must be and shows what was given, so the fix
is in the message. Scalars come back as Python ``float``/``int``/``bool``, arrays as float64.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "check_real",
    "check_positive",
    "check_nonnegative",
    "check_count",
    "check_bool",
    "check_array",
]


def _describe(value: object) -> str:
    return f"{value!r} ({type(value).__name__})"


def _shape_text(shape: tuple[int | None, ...]) -> str:
    entries = ["n" if n is None else str(n) for n in shape]
    return "(" + ", ".join(entries) + ("," if len(entries) == 1 else "") + ")"


def _real(name: str, value: object) -> float:
    """``value`` as a float if it is one real number (finite or not), else TypeError."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a real number, got the bool {value!r}; pass a number "
                        f"such as {float(value)!r}")
    if isinstance(value, Real):
        return float(value)
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        return float(value)
    raise TypeError(f"{name} must be a real number (an int or a float), got {_describe(value)}; "
                    f"pass a single number")


def check_real(name: str, value: object, *, low: float | None = None,
               high: float | None = None) -> float:
    """``value`` as a float if it is a finite real number in [low, high] (bounds optional).

    A bool, a string, a complex number or a sequence raise TypeError; NaN, inf or a value out
    of the bounds raise ValueError. 0-d numeric arrays and numpy scalars count as numbers.
    """
    result = _real(name, value)
    if not math.isfinite(result):
        raise ValueError(f"{name} must be finite, got {value!r}; pass a finite number")
    if low is not None and result < low:
        raise ValueError(f"{name} must be >= {low!r}, got {value!r}")
    if high is not None and result > high:
        raise ValueError(f"{name} must be <= {high!r}, got {value!r}")
    return result


def check_positive(name: str, value: object, *, high: float | None = None) -> float:
    """``value`` as a float if it is finite and > 0 (and <= ``high`` if given)."""
    result = check_real(name, value, high=high)
    if result <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}; pass a positive number")
    return result


def check_nonnegative(name: str, value: object, *, high: float | None = None) -> float:
    """``value`` as a float if it is finite and >= 0 (and <= ``high`` if given)."""
    result = check_real(name, value, high=high)
    if result < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}; pass zero or a positive number")
    return result


def check_count(name: str, value: object, *, minimum: int = 0) -> int:
    """``value`` as an int if it is an integer >= ``minimum`` (a count of steps, cars, ...).

    Floats (even 3.0) and bools raise TypeError: a count is never rounded silently.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an int, got {_describe(value)}; pass a whole number "
                        f"such as {minimum}")
    result = int(value)
    if result < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return result


def check_bool(name: str, value: object) -> bool:
    """``value`` if it is a Python bool; 0/1, strings and numpy bools raise TypeError."""
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be True or False, got {_describe(value)}")
    return value


def check_array(name: str, value: object, *, ndim: int | tuple[int, ...] | None = None,
                shape: tuple[int | None, ...] | None = None) -> NDArray[np.float64]:
    """``value`` as a finite float64 array (not copied if it already is one).

    ``ndim``: the allowed number(s) of dimensions; ``shape``: the required shape, None entries
    matching any length. A non-real dtype (bool, complex, str, object) raises TypeError; a
    ragged nested sequence, a wrong ndim or shape, NaN or inf raise ValueError.
    """
    try:
        array = np.asarray(value)
    except ValueError as exc:  # ragged nested sequences
        raise ValueError(f"{name} must be a rectangular numeric array (rows of equal length): "
                         f"{exc}") from exc
    if array.dtype.kind not in "iuf":
        hint = "; pass its real part or magnitude" if array.dtype.kind == "c" else ""
        raise TypeError(f"{name} must be an array of real numbers, got dtype {array.dtype}{hint}")
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if array.ndim not in allowed:
            wanted = " or ".join(f"{n}-D" for n in allowed)
            raise ValueError(f"{name} must be {wanted}, got shape {array.shape}")
    if shape is not None:
        if len(shape) != array.ndim or any(want is not None and want != got
                                           for want, got in zip(shape, array.shape)):
            raise ValueError(f"{name} must have shape {_shape_text(shape)} (n: any length), "
                             f"got {array.shape}")
    array = array.astype(np.float64, copy=False)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must not contain NaN or inf (all entries finite)")
    return array
