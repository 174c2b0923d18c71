"""Episode metrics of finished episodes, from the signals the core records every period."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .metrics import EPISODE_METRIC_UNITS, episode_metrics
from .simulation import Simulation

__all__ = ["batch_episode_metrics", "single_episode_metrics", "COIL_RESISTANCE"]

#: Coil resistance [ohm] used for the coil-power metric (a typical automotive MR damper coil).
COIL_RESISTANCE = 1.0


def batch_episode_metrics(sim: Simulation, cars: NDArray[np.intp]) -> dict[str, Any]:
    """``metrics.episode_metrics`` of the episodes of ``cars`` so far, sampled at the control
    rate: a dict of arrays of len(cars) (NaN, or "" for comfort_class, where an episode is
    shorter than 2 periods or not finite), plus ``_valid`` (bool array)."""
    task = sim.task
    steps = sim.step_index[cars]
    out: dict[str, Any] = {key: np.full(len(cars), np.nan) for key in EPISODE_METRIC_UNITS}
    out["comfort_class"] = [""] * len(cars)
    valid = np.zeros(len(cars), dtype=np.bool_)
    for length in np.unique(steps):
        rows = np.flatnonzero(steps == length)
        if length < 2:
            continue
        data = sim.history[:length, cars[rows]]                       # (length, k, 4)
        good = np.all(np.isfinite(data), axis=(0, 2))
        rows, data = rows[good], data[:, good]
        if rows.size == 0:
            continue
        result = episode_metrics(
            body_acc=data[:, :, 0].T, deflection=data[:, :, 1].T, tire_force=data[:, :, 2].T,
            current=data[:, :, 3].T, dt=task.control_dt, static_load=task.params.static_load,
            stroke=task.params.stroke, coil_resistance=COIL_RESISTANCE,
            switch_threshold=0.5 * task.max_current)
        for key, values in result.items():
            if key == "comfort_class":
                for row, label in zip(rows, values):
                    out[key][row] = label
            else:
                out[key][rows] = values
        valid[rows] = True
    out["_valid"] = valid
    return out


def single_episode_metrics(sim: Simulation, car: int = 0) -> dict[str, float | str]:
    """The episode metrics of one car as Python floats (empty if not valid, see above)."""
    batch = batch_episode_metrics(sim, np.array([car]))
    if not batch["_valid"][0]:
        return {}
    return {key: (values[0] if isinstance(values, list) else float(values[0]))
            for key, values in batch.items() if key != "_valid"}
