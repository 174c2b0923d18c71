"""Per-episode recording of the metric signals and the episode metrics of the final step."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .dynamics import SIGNAL_INDEX
from .metrics import EPISODE_METRIC_UNITS, episode_metrics
from .simulation import SuspensionTask

__all__ = ["EpisodeRecorder", "RECORDED_SIGNALS", "COIL_RESISTANCE"]

#: Signals kept for the episode metrics, sampled at the end of every control period.
RECORDED_SIGNALS: tuple[str, ...] = ("body_acc", "deflection", "tire_force", "current")
_RECORDED_INDEX = np.array([SIGNAL_INDEX[s] for s in RECORDED_SIGNALS], dtype=np.intp)

#: Coil resistance [ohm] used for the coil-power metric (a typical automotive MR damper coil).
COIL_RESISTANCE = 1.0


class EpisodeRecorder:
    """Keeps (n_steps, n_cars, 4) samples of RECORDED_SIGNALS for the running episodes."""

    def __init__(self, task: SuspensionTask, n: int) -> None:
        self.task = task
        self.history = np.zeros((task.n_steps, n, len(RECORDED_SIGNALS)))

    def start(self, car: int) -> None:
        """Forget car ``car``'s samples (a new episode starts)."""
        self.history[:, car] = 0.0

    def record(self, signals: NDArray[np.float64], step_index: NDArray[np.int64],
               cars: NDArray[np.intp] | None = None) -> None:
        """Store the signals just reached by ``cars`` (all if None): ``signals`` rows
        (k, N_SIGNALS), or one row (N_SIGNALS,) for car 0, after control period ``step_index``
        (the counts after the step, so row step_index - 1 of the history)."""
        if signals.ndim == 1:
            self.history[step_index[0] - 1, 0] = signals[_RECORDED_INDEX]
        else:
            rows = np.arange(signals.shape[0]) if cars is None else cars
            self.history[step_index - 1, rows] = signals[:, _RECORDED_INDEX]

    def metrics(self, car: int, steps: int) -> dict[str, float | str]:
        """``metrics.episode_metrics`` of car ``car``'s first ``steps`` samples; an empty dict if
        the episode is shorter than 2 steps or its signals are not finite."""
        batch = self.batch_metrics(np.array([car]), np.array([steps]))
        if not batch["_valid"][0]:
            return {}
        return {key: (values[0] if isinstance(values, list) else float(values[0]))
                for key, values in batch.items() if key != "_valid"}

    def batch_metrics(self, cars: NDArray[np.intp], steps: NDArray[np.int64]) -> dict[str, Any]:
        """Episode metrics of several cars at once: a dict of arrays of len(cars) (NaN, or ""
        for comfort_class, where an episode is too short or not finite), plus ``_valid``."""
        task = self.task
        out: dict[str, Any] = {key: np.full(len(cars), np.nan) for key in EPISODE_METRIC_UNITS}
        out["comfort_class"] = [""] * len(cars)
        valid = np.zeros(len(cars), dtype=np.bool_)
        for length in np.unique(steps):
            rows = np.flatnonzero(steps == length)
            if length < 2:
                continue
            data = self.history[:length, cars[rows]]                     # (length, k, 4)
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
