"""Actions of both envs: validated, clipped to the action box and counted, turned into the
coil current [A] each car holds over the next control period.

``action="current"`` (default): the action is the current, clipped to [0, I_max].
``action="force"``: the action is the desired damper force [N] in [-max_force, max_force],
realised through the damper's exact inverse at the deflection rate of the control instant: the
current whose force there is nearest (``Damper.current_for_force``). A force the damper cannot
give at that instant (outside [F(v, 0 A), F(v, I_max)]) counts as clipped, like a current
outside [0, I_max].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .dynamics import SIGNAL_INDEX
from .simulation import SuspensionTask

__all__ = ["check_commands", "check_command", "actions_to_commands", "action_to_command",
           "action_bounds"]

_RATE = SIGNAL_INDEX["deflection_rate"]
#: Action dtypes the compiled clip takes as they are (any other real dtype is converted first).
_KERNEL_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def action_bounds(task: SuspensionTask) -> tuple[float, float]:
    """(low, high) of the single env's action box: [A] or, for the force action, [N]."""
    if task.action == "force":
        return -task.max_force, task.max_force  # type: ignore[operator]
    return 0.0, task.max_current


@njit(cache=True)
def _clip_into(actions: NDArray[np.floating], low: float, high: float, count_low: float,
               count_high: float, out: NDArray[np.float64], clipped: NDArray[np.bool_]) -> int:
    """out = actions[:, 0] clipped to [low, high], marking those below count_low or above
    count_high as clipped; returns the count of non-finite actions (then out is incomplete)."""
    bad = 0
    for i in range(out.size):
        value = float(actions[i, 0])
        if not math.isfinite(value):
            bad += 1
        below = value < low
        above = value > high
        clipped[i] = value < count_low or value > count_high
        out[i] = low if below else (high if above else value)
    return bad


def check_commands(action: object, max_current: float, out: NDArray[np.float64],
                   low: float = 0.0) -> NDArray[np.bool_]:
    """Validate a batch of actions of shape (n, 1) with n = out.size and write them, clipped to
    [low, max_current], into ``out``; returns the mask of clipped actions (an action at the box's
    float32 image of a bound is in range). NaN/inf, a non-numeric dtype or a wrong shape raise
    ValueError (``out`` is then unchanged)."""
    n = out.size
    if not (isinstance(action, np.ndarray) and action.dtype in _KERNEL_DTYPES):
        action = _real_array("actions", action)
    if action.shape != (n, 1):
        raise ValueError(f"actions must have shape {(n, 1)}, got {action.shape}")
    values = np.empty(n)
    clipped = np.empty(n, dtype=np.bool_)
    high = float(max_current)
    if _clip_into(action, float(low), high, -_count_limit(-float(low)), _count_limit(high),
                  values, clipped):
        rows = np.flatnonzero(~np.isfinite(action[:, 0]))
        raise ValueError(f"actions must be finite; sub-env(s) {rows[:10].tolist()} "
                         f"got {action[rows[:10], 0].tolist()}")
    out[:] = values
    return clipped


def check_command(action: object, max_current: float) -> tuple[float, bool]:
    """Single-car fast path of ``check_commands`` for the current action: (command [A]
    clipped, whether it was clipped)."""
    value = _single_value(action)
    if value < 0.0:
        return 0.0, True
    if value > max_current:  # the action space's float32 high is not counted as clipped
        return max_current, value > _count_limit(max_current)
    return value, False


def _real_array(name: str, action: object) -> NDArray[np.float64]:
    """``action`` as a float64 array if it holds real numbers (any int or float dtype, float16
    included); a complex, boolean, string or object action raises TypeError."""
    array = action if isinstance(action, np.ndarray) else None
    if array is None:
        try:
            array = np.asarray(action)
        except ValueError as error:  # ragged nested sequences
            raise ValueError(f"{name} must be a rectangular numeric array, got {action!r}") from error
    if array.dtype.kind not in "iuf":
        hint = " (pass its real part)" if array.dtype.kind == "c" else ""
        raise TypeError(f"{name} must be real numbers, got dtype {array.dtype}{hint}: {action!r}")
    return array.astype(np.float64, copy=False)


def _single_value(action: object) -> float:
    """The single env's action as a float: shape (1,), finite, else ValueError (TypeError for a
    complex, boolean or non-numeric action)."""
    if isinstance(action, np.ndarray) and action.shape == (1,) and action.dtype.kind in "fiu":
        value = float(action[0])
    else:
        array = _real_array("action", action)
        if array.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {array.shape}")
        value = float(array[0])
    if not math.isfinite(value):
        raise ValueError(f"action must be finite, got {value!r}")
    return value


def actions_to_commands(task: SuspensionTask, action: object, signals: NDArray[np.float64],
                        out: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Validate a batch of actions (n, 1) and write each car's current [A] into ``out``;
    ``signals`` are the cars' current signal rows (the force action reads the deflection
    rate). Returns the mask of clipped actions (see the module docstring)."""
    if task.action == "current":
        return check_commands(action, task.max_current, out)
    forces = np.empty(out.size)
    clipped = check_commands(action, task.max_force, forces, low=-task.max_force)  # type: ignore[arg-type]
    outside = np.empty(out.size, dtype=np.bool_)
    task.damper.realise_into(forces, np.ascontiguousarray(signals[_RATE], dtype=np.float64),
                             task.force_tolerance, out, outside)  # type: ignore[arg-type]
    return clipped | outside


def action_to_command(task: SuspensionTask, action: object,
                      signals: NDArray[np.float64]) -> tuple[float, bool]:
    """The single env's action: (current [A], whether it was clipped)."""
    if task.action == "current":
        return check_command(action, task.max_current)
    force = _single_value(action)  # the desired force [N]
    limit = task.max_force
    clipped = force < -_count_limit(limit) or force > _count_limit(limit)  # type: ignore[arg-type]
    force = min(max(force, -limit), limit)  # type: ignore[type-var]
    rate = float(signals[_RATE, 0])  # deflection rate [m/s]
    current, outside = task.damper.current_for_scalar(force, rate, task.force_tolerance)  # type: ignore[union-attr]
    return current, clipped or outside


def _count_limit(bound: float) -> float:
    """Actions beyond this count as clipped: the bound, or its float32 image if that lies
    farther out (an action at the action space's float32 bound is in range)."""
    return max(bound, float(np.float32(bound)))
