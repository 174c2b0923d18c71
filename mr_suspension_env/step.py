"""The step output of both envs, built in one place for n cars (n = 1 for the single env).

``step_batch`` turns a Simulation's last period into rewards, flags and per-car info values,
with the non-finite rule applied once; ``vector_info`` lays them out as Gymnasium's masked
vector infos, ``single_info`` as the single env's dict of Python scalars.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .dynamics import COST_NAMES, SIGNAL_INDEX
from .episode import streamed_metrics
from .simulation import Simulation

__all__ = ["INFO_SIGNALS", "INFO_KEYS", "REWARD_TERM_KEYS", "NON_FINITE_REWARD", "StepBatch",
           "step_batch", "reset_info", "RESET_KEYS", "vector_info", "single_info", "add_masked"]

#: Signals copied into every step's info (SI units; see dynamics.SIGNAL_NAMES).
INFO_SIGNALS: tuple[str, ...] = ("body_acc", "deflection", "tire_force", "current", "road_height")
INFO_ROWS = np.array([SIGNAL_INDEX[name] for name in INFO_SIGNALS], dtype=np.intp)
REWARD_TERM_KEYS: tuple[str, ...] = tuple(f"reward_{name}" for name in COST_NAMES)
#: Per-car float entries of every step's info, in the row order of ``StepBatch.values``.
INFO_KEYS: tuple[str, ...] = (*INFO_SIGNALS, *REWARD_TERM_KEYS, "time")
#: Per-car entries of a reset's info.
RESET_KEYS: tuple[str, ...] = (*INFO_SIGNALS, "time")
_ALWAYS = frozenset(RESET_KEYS)  # reported for every sub-env, stepped or not
#: Reward of the step on which the state became non-finite (finite, so learners ingest no NaN).
NON_FINITE_REWARD = -1.0e6


class StepBatch(NamedTuple):
    """One step of n cars; arrays of length n unless noted."""

    observation: NDArray[np.float32]   # (n, k), non-finite entries zeroed
    rewards: NDArray[np.float64]
    terminated: NDArray[np.bool_]      # the state became non-finite
    truncated: NDArray[np.bool_]       # the episode reached its length
    values: NDArray[np.float64]        # (len(INFO_KEYS), n)
    ended: NDArray[np.intp] | None     # cars whose episode ended, None if none did
    metrics: dict[str, Any] | None     # streamed_metrics of the ended cars


def reset_info(sim: Simulation) -> dict[str, NDArray[np.float64]]:
    """The per-car info of a reset (RESET_KEYS: the info signals and time), new arrays."""
    values = np.empty((len(RESET_KEYS), sim.n))
    values[:-1] = sim.cars.signals[INFO_ROWS]
    values[-1] = sim.cars.period * sim.task.control_dt
    return dict(zip(RESET_KEYS, values))


def step_batch(sim: Simulation, observation: NDArray[np.float32], n_ended: int) -> StepBatch:
    """The outputs of ``sim``'s last period (``observation`` and ``n_ended`` from advance)."""
    cars = sim.cars
    k = len(INFO_KEYS)
    out = np.empty((k + 3, sim.n))  # INFO_KEYS rows, the reward, the two flags: one fresh array
    _gather_entry(cars.signals, cars.returns, cars.flags, cars.period, sim.task.control_dt,
                  INFO_ROWS, out)
    values, rewards = out[:k], out[k]
    terminated, truncated = out[k + 1] > 0.0, out[k + 2] > 0.0
    if not n_ended:
        return StepBatch(observation, rewards, terminated, truncated, values, None, None)
    if terminated.any():  # the terms are NaN or inf: the penalty replaces them
        rewards[terminated] = NON_FINITE_REWARD
        values[len(INFO_SIGNALS):-1, terminated] = 0.0
        observation[terminated] = np.nan_to_num(observation[terminated], nan=0.0, posinf=0.0,
                                                neginf=0.0)
    ended = np.flatnonzero(terminated | truncated)
    return StepBatch(observation, rewards, terminated, truncated, values, ended,
                     streamed_metrics(sim, ended))


_GATHER_SIGNATURE = "void(f8[:, ::1], f8[:, ::1], b1[:, ::1], i8[::1], f8, intp[::1], f8[:, ::1])"


@njit(_GATHER_SIGNATURE, cache=True)
def _gather(signals: NDArray[np.float64], returns: NDArray[np.float64], flags: NDArray[np.bool_],
            period: NDArray[np.int64], control_dt: float, rows: NDArray[np.intp],
            out: NDArray[np.float64]) -> None:
    """Fill a step's fresh array in one pass: INFO_KEYS rows (the signal ``rows``, the reward
    terms, time), then the reward and the flags (1.0 for True)."""
    n = period.size
    k = rows.size
    terms = returns.shape[0] - 1
    for q in range(k):
        for i in range(n):
            out[q, i] = signals[rows[q], i]
    for q in range(terms):
        for i in range(n):
            out[k + q, i] = returns[q + 1, i]
    t = k + terms
    for i in range(n):
        out[t, i] = period[i] * control_dt
        out[t + 1, i] = returns[0, i]
        out[t + 2, i] = 1.0 if flags[0, i] else 0.0
        out[t + 3, i] = 1.0 if flags[1, i] else 0.0


# the compiled entry point: skips the dispatcher's argument typing (a microsecond a step)
_gather_entry = _gather.overloads[_gather.signatures[0]].entry_point


def add_masked(info: dict[str, Any], key: str, values: Any, mask: NDArray[np.bool_]) -> None:
    """Gymnasium's vector-info convention: the values and their ``_key`` mask."""
    info[key] = values
    info[f"_{key}"] = mask


def vector_info(batch: StepBatch, active: NDArray[np.bool_], clipped: NDArray[np.bool_],
                clipped_total: NDArray[np.int64]) -> dict[str, Any]:
    """Masked infos of n sub-envs; ``active`` masks the entries of sub-envs that stepped."""
    info: dict[str, Any] = {}
    every = np.ones(active.size, dtype=np.bool_)  # fresh masks every step (shared by the keys
    active = active.copy()                        # of this step, never with a later step)
    for row, key in enumerate(INFO_KEYS):
        add_masked(info, key, batch.values[row], every if key in _ALWAYS else active)
    add_masked(info, "action_clipped", clipped, active)
    add_masked(info, "clipped_actions", clipped_total.copy(), active)
    if batch.ended is not None:
        if batch.terminated.any():
            add_masked(info, "reward_non_finite",
                       np.where(batch.terminated, NON_FINITE_REWARD, 0.0), batch.terminated.copy())
            add_masked(info, "non_finite_state", batch.terminated.copy(), batch.terminated.copy())
        add_masked(info, "episode_metrics", _spread(batch.metrics, batch.ended, active.size),
                   batch.terminated | batch.truncated)
    return info


def _spread(metrics: dict[str, Any], cars: NDArray[np.intp], n: int) -> dict[str, Any]:
    """Episode metrics of the cars that ended as full-length masked arrays."""
    mask = np.zeros(n, dtype=np.bool_)
    mask[cars] = metrics["_valid"]
    out: dict[str, Any] = {}
    for key, values in metrics.items():
        if key == "_valid":
            continue
        full = np.full(n, "", dtype=object) if key == "comfort_class" else np.full(n, np.nan)
        full[cars] = values
        add_masked(out, key, full, mask)
    return out


def single_info(batch: StepBatch, clipped: bool, clipped_total: int) -> dict[str, Any]:
    """The single env's info (car 0) as Python scalars."""
    info: dict[str, Any] = dict(zip(INFO_KEYS, batch.values[:, 0].tolist()))
    info["action_clipped"] = clipped
    info["clipped_actions"] = clipped_total
    if batch.ended is not None:
        if batch.terminated[0]:
            info["non_finite_state"] = True
            info["reward_non_finite"] = NON_FINITE_REWARD
        metrics = batch.metrics
        if metrics["_valid"][0]:
            info["episode_metrics"] = {
                key: (values[0] if isinstance(values, list) else float(values[0]))
                for key, values in metrics.items() if key != "_valid"}
        else:
            info["episode_metrics"] = {}
    return info
