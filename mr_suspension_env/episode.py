"""Episode metrics from the totals the kernel accumulates at the physics rate.

The kernel updates, every RK4 step ``sim_dt``, sums and peaks of the body acceleration (raw and
ISO 2631-1 Wk-weighted), the dynamic tire force, the deflection and the current
(``kernel.TOTAL_NAMES``), so an episode's metrics cost O(1) per car at its end, however long it
ran, and no fast switching between control instants escapes them. ``metrics`` keeps the exact
offline definitions (frequency-domain Wk over a whole record); the tests hold the two together.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .kernel import (T_ACC_PEAK, T_ACC_SQ, T_ACC_W_4, T_ACC_W_SQ, T_CUR_ABS, T_CUR_CHANGE,
                     T_CUR_SQ, T_DEFL_PEAK, T_DEFL_SQ, T_HITS, T_LIFT, T_SWITCHES, T_TIRE,
                     T_TIRE_SQ)
from .metrics import comfort_reaction
from .simulation import Simulation

__all__ = ["streamed_metrics", "COIL_RESISTANCE"]

#: Coil resistance [ohm] used for the coil-power metric (a typical automotive MR damper coil).
COIL_RESISTANCE = 1.0


def streamed_metrics(sim: Simulation, cars: NDArray[np.intp]) -> dict[str, Any]:
    """The episode metrics (the keys of ``metrics.EPISODE_METRIC_UNITS``) of ``cars`` so far: a dict of
    arrays of len(cars), ``comfort_class`` a list of labels, plus ``_valid`` (bool array):
    False, with NaN values and "" labels, where an episode has not run 2 periods or is not
    finite. Means are over the physics steps: a_w = sqrt(mean a_w^2), VDV =
    (sum a_w^4 sim_dt)^(1/4), DLC = std(tire force) / static load, current_rate = total
    variation of I / duration, switching_rate = crossings of I_max / 2 per second."""
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite episodes are masked
        return _metrics(sim, cars)


def _metrics(sim: Simulation, cars: NDArray[np.intp]) -> dict[str, Any]:
    task = sim.task
    totals = sim.streams.totals[:, cars]
    samples = sim.cars.period[cars] * task.n_sub
    valid = (sim.cars.period[cars] >= 2) & np.all(np.isfinite(totals), axis=0)
    count = np.where(valid, samples, 1).astype(np.float64)
    duration = count * task.sim_dt
    tire_mean = totals[T_TIRE] / count
    tire_var = np.maximum(totals[T_TIRE_SQ] / count - tire_mean * tire_mean, 0.0)
    a_w = np.sqrt(totals[T_ACC_W_SQ] / count)
    out: dict[str, Any] = {
        "body_acc_rms": np.sqrt(totals[T_ACC_SQ] / count),
        "body_acc_wk_rms": a_w,
        "vdv": (totals[T_ACC_W_4] * task.sim_dt) ** 0.25,
        "body_acc_peak": totals[T_ACC_PEAK].copy(),
        "dlc": np.sqrt(tire_var) / task.params.static_load,
        "lift_off_fraction": totals[T_LIFT] / count,
        "deflection_rms": np.sqrt(totals[T_DEFL_SQ] / count),
        "deflection_max": totals[T_DEFL_PEAK].copy(),
        "stroke_hits": totals[T_HITS].copy(),
        "current_mean": totals[T_CUR_ABS] / count,
        "coil_power": totals[T_CUR_SQ] / count * COIL_RESISTANCE,
        "current_rate": totals[T_CUR_CHANGE] / duration,
        "switching_rate": totals[T_SWITCHES] / duration,
        "duration": duration,
    }
    for key, values in out.items():
        values[~valid] = np.nan
    out["comfort_class"] = [comfort_reaction(float(a)) if ok else "" for a, ok in zip(a_w, valid)]
    out["_valid"] = valid
    return out
