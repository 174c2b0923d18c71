"""The batch step kernel: one control period of n cars, their roads and their episode totals.

Everything a period needs lives in three typed bundles (numba named tuples):

* ``Plant``: constants of the quarter car, its damper and the task (SI units);
* ``Cars``: run-time arrays of the n cars (state, command, signals, reward, flags);
* ``Streams``: per-car road streams and episode accumulators.

Roads: each car's road height [m] and velocity [m/s] on the half-step grid t = j sim_dt / 2 is
``table[j, :, column of the car] + filter state``. Tabulated roads (deterministic profiles, or random roads
without a stream) fill a column once; streamed roads (ISO 8608 by shaping filter) advance a
two-state filter per half step from counter-based noise, so a reset costs O(1) per car and no
memory grows with the episode. Cars at different periods advance in the same call.

Episode totals are accumulated at the physics rate, every RK4 step (``TOTAL_NAMES``), including
the ISO 2631-1 Wk filter run as second-order sections, so nothing of the episode's length is
stored; ``episode.py`` turns them into metrics.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, NamedTuple

import llvmlite.binding as llvm
import numpy as np
from numba import njit
from numpy.typing import NDArray

from .dynamics import N_COSTS, N_SIGNALS, Physics, _forces, _rk4_step, _store_force_signals, _store_state_signals
from .road_filter import road_filter_step, road_noise

__all__ = ["Plant", "Cars", "Streams", "TOTAL_NAMES", "N_TOTALS", "N_WK_SECTIONS", "advance",
           "PARALLEL_THRESHOLD", "WK_ROW", "PREVIEW_ROW", "observe", "start_preview"]

# The batch loop touches a dozen array rows; LLVM's default budget of run-time alias checks
# (128) is too small for it and leaves the loop scalar. Raising it changes no result.
llvm.set_option("", "-vectorize-memory-check-threshold=1024")

#: Episode totals accumulated every physics step (rows of ``Streams.totals``).
TOTAL_NAMES: tuple[str, ...] = (
    "acc_sq",          # sum z_s''^2 [m^2/s^4]
    "acc_w_sq",        # sum a_w^2, a_w the Wk-weighted z_s'' [m^2/s^4]
    "acc_w_4",         # sum a_w^4 [m^4/s^8]
    "acc_peak",        # max |z_s''| [m/s^2]
    "tire",            # sum dynamic tire force [N]
    "tire_sq",         # sum (dynamic tire force)^2 [N^2]
    "lift_off",        # count of steps with no contact force
    "deflection_sq",   # sum (z_s - z_u)^2 [m^2]
    "deflection_peak", # max |z_s - z_u| [m]
    "stroke_hits",     # entries into |z_s - z_u| >= stroke
    "outside",         # 1 while |z_s - z_u| >= stroke (state of the hit counter)
    "current_abs",     # sum |I| [A]
    "current_sq",      # sum I^2 [A^2]
    "current_change",  # sum |I_k - I_(k-1)| [A]
    "current_last",    # I of the last step [A]
    "switches",        # crossings of the switch threshold
    "above",           # 1 while I >= threshold (state of the crossing counter)
)
(T_ACC_SQ, T_ACC_W_SQ, T_ACC_W_4, T_ACC_PEAK, T_TIRE, T_TIRE_SQ, T_LIFT, T_DEFL_SQ, T_DEFL_PEAK,
 T_HITS, T_OUTSIDE, T_CUR_ABS, T_CUR_SQ, T_CUR_CHANGE, T_CUR_LAST, T_SWITCHES, T_ABOVE) = range(17)
N_TOTALS = len(TOTAL_NAMES)
N_WK_SECTIONS = 4  # Wk = four biquads; two states each (transposed direct form II)

# Rows of ``Cars.signals`` after dynamics.SIGNAL_NAMES: the Wk filter states (when observed),
# then the preview: road heights at the preview points, then road velocities there.
WK_ROW = N_SIGNALS
PREVIEW_ROW = N_SIGNALS + 2 * N_WK_SECTIONS

PARALLEL_THRESHOLD = 256  # cars; below it the serial build is faster
BLOCK = 128               # least cars per thread


class Plant(NamedTuple):
    """Constants of one task (SI units); built once by ``Simulation``."""

    physics: Physics                   # the quarter car's constants
    damper_table: NDArray[np.float64]  # damper.table (see damper.py)
    static_load: float                 # (m_s + m_u) g [N]
    stroke: float                      # [m]
    max_current: float                 # [A]
    switch_threshold: float            # current whose crossings count as switches [A]
    weights: NDArray[np.float64]       # reward weights, COST_NAMES order
    wk_sections: NDArray[np.float64]   # (N_WK_SECTIONS, 6) Wk at sim_dt, scipy sos layout
    sim_dt: float                      # RK4 step [s]
    substeps: int                      # RK4 steps per control period
    max_periods: int                   # truncation length [periods]
    observe_wk: bool                   # copy the Wk states into signal rows WK_ROW..
    preview_stride: int                # RK4 steps between preview points
    preview_points: int                # preview points (0: no preview)
    observation_noise: NDArray[np.float64]  # (k,) std of each observation column
    noisy: bool                        # any observation_noise > 0


class Cars(NamedTuple):
    """Run-time arrays of n cars, batch last except ``observation`` (n, k), the layout envs
    return (written by ``advance`` for the active cars)."""

    state: NDArray[np.float64]         # (5, n) dynamics.STATE_NAMES
    command: NDArray[np.float64]       # (n,) current held over the period [A]
    active: NDArray[np.bool_]          # (n,) cars to advance
    period: NDArray[np.int64]          # (n,) periods done in each car's episode
    signals: NDArray[np.float64]       # (PREVIEW_ROW + 2 points, n) at each car's current time
    returns: NDArray[np.float64]       # (1 + N_COSTS, n) reward, then -weight * cost terms
    flags: NDArray[np.bool_]           # (2, n) terminated (non-finite), truncated
    observation: NDArray[np.float32]   # (n, k) the observed signal rows
    observation_index: NDArray[np.intp]  # (k,) rows of signals observed


class Streams(NamedTuple):
    """Per-car road streams and episode accumulators."""

    road_state: NDArray[np.float64]    # (2, n) shaping-filter height [m] and velocity [m/s]
    road_coefficients: NDArray[np.float64]  # (7, n) packed filter coefficients (0: no stream)
    road_key: NDArray[np.uint64]       # (n,) noise key of each car's stream
    road_table: NDArray[np.float64]    # (rows, 2, columns) tabulated heights and velocities
    road_column: NDArray[np.intp]      # (n,) each car's table column (0: zeros)
    road_window: NDArray[np.float64]   # (2 substeps + 1, 2, n) the table over the coming period
    scratch: NDArray[np.float64]       # (4, n) body_acc, tire force, deflection, current of a step
    wk_state: NDArray[np.float64]      # (2 N_WK_SECTIONS, n) Wk filter states
    totals: NDArray[np.float64]        # (N_TOTALS, n) episode totals, TOTAL_NAMES
    lead_state: NDArray[np.float64]    # (2, n) the road filter at the farthest preview point
    preview_ring: NDArray[np.float64]  # (2, reach + 1, n) road height, velocity at RK4 step m
                                       #   in row m % (reach + 1), up to the farthest point
    noise_key: NDArray[np.uint64]      # (n,) key of each car's observation noise


@njit(cache=True)
def _fill_window(table: NDArray[np.float64], column: NDArray[np.intp],
                 window: NDArray[np.float64], period: NDArray[np.int64], n_sub: int, lo: int,
                 hi: int) -> None:
    """Copy each car's tabulated road (its table ``column``) over its coming period (half-steps
    0 .. 2 n_sub) into ``window`` (2 n_sub + 1, 2, n): the RK4 loop then reads contiguous rows
    although the cars may be at different periods and share columns."""
    for j in range(2 * n_sub + 1):
        for i in range(lo, hi):
            row = 2 * period[i] * n_sub + j
            window[j, 0, i] = table[row, 0, column[i]]
            window[j, 1, i] = table[row, 1, column[i]]


@njit(cache=True, inline="always")
def _biquad(sections: NDArray[np.float64], k: int, wk: NDArray[np.float64], i: int,
            x: float) -> float:
    """Sample x through Wk section k (transposed direct form II), its states those of car i."""
    s1, s2 = wk[2 * k, i], wk[2 * k + 1, i]
    y = sections[k, 0] * x + s1
    wk[2 * k, i] = sections[k, 1] * x - sections[k, 4] * y + s2
    wk[2 * k + 1, i] = sections[k, 2] * x - sections[k, 5] * y
    return y


# The totals loops update every car of the block without selects (a select per state keeps
# LLVM from vectorising them); ``advance_block`` puts idle cars' totals back afterwards.

@njit(cache=True, inline="always")
def _comfort_totals(sections: NDArray[np.float64], wk: NDArray[np.float64],
                    totals: NDArray[np.float64], scratch: NDArray[np.float64],
                    returns: NDArray[np.float64], first: np.uint64, last: np.uint64) -> None:
    """Body acceleration (scratch row 0) through Wk (four sections, written out: a loop over
    them keeps LLVM from vectorising over the cars); its squares, fourth powers and peak, and
    a_w^2 into the period's comfort_wk cost (returns row 5; idle cars' is zeroed later)."""
    for i in range(first, last):
        body_acc = scratch[0, i]
        acc_w = _biquad(sections, 0, wk, i, body_acc)
        acc_w = _biquad(sections, 1, wk, i, acc_w)
        acc_w = _biquad(sections, 2, wk, i, acc_w)
        acc_w = _biquad(sections, 3, wk, i, acc_w)
        acc_w_sq = acc_w * acc_w
        totals[T_ACC_SQ, i] += body_acc * body_acc
        totals[T_ACC_W_SQ, i] += acc_w_sq
        returns[5, i] += acc_w_sq
        totals[T_ACC_W_4, i] += acc_w_sq * acc_w_sq
        totals[T_ACC_PEAK, i] = max(totals[T_ACC_PEAK, i], abs(body_acc))


@njit(cache=True, inline="always")
def _road_totals(totals: NDArray[np.float64], scratch: NDArray[np.float64], stroke: float,
                 static_load: float, first: np.uint64, last: np.uint64) -> None:
    """Tire force (scratch row 1) and deflection (row 2): sums, squares, lift-off, peak and
    entries into the stroke."""
    for i in range(first, last):
        f_tire, deflection = scratch[1, i], scratch[2, i]
        abs_defl = abs(deflection)
        outside = 1.0 if abs_defl >= stroke else 0.0
        totals[T_TIRE, i] += f_tire
        totals[T_TIRE_SQ, i] += f_tire * f_tire
        totals[T_LIFT, i] += 1.0 if static_load + f_tire <= 0.0 else 0.0
        totals[T_DEFL_SQ, i] += deflection * deflection
        totals[T_DEFL_PEAK, i] = max(totals[T_DEFL_PEAK, i], abs_defl)
        totals[T_HITS, i] += outside * (1.0 - totals[T_OUTSIDE, i])
        totals[T_OUTSIDE, i] = outside


@njit(cache=True, inline="always")
def _current_totals(totals: NDArray[np.float64], scratch: NDArray[np.float64],
                    threshold: float, steps: float, first: np.uint64, last: np.uint64) -> None:
    """The applied current (scratch row 3) held for ``steps`` physics steps: |I| and I^2
    sums, its change from the last step and crossings of ``threshold``."""
    for i in range(first, last):
        current = scratch[3, i]
        above = 1.0 if current >= threshold else 0.0
        totals[T_CUR_ABS, i] += steps * abs(current)
        totals[T_CUR_SQ, i] += steps * current * current
        totals[T_CUR_CHANGE, i] += abs(current - totals[T_CUR_LAST, i])
        totals[T_CUR_LAST, i] = current
        totals[T_SWITCHES, i] += abs(above - totals[T_ABOVE, i])
        totals[T_ABOVE, i] = above


@njit(cache=True)
def _keep_idle(active: NDArray[np.bool_], wk: NDArray[np.float64], totals: NDArray[np.float64],
               lo: int, hi: int) -> tuple[bool, NDArray[np.float64], NDArray[np.float64]]:
    """(whether a car of lo..hi is idle, copies of the block's Wk states and totals if so)."""
    idle = False
    for i in range(lo, hi):
        idle |= not active[i]
    width = hi - lo if idle else 0
    kept_wk = np.empty((wk.shape[0], width))
    kept_totals = np.empty((totals.shape[0], width))
    # element loops, not slice assignments: numba compiles a slice assignment's shape-mismatch
    # error path (string formatting), seconds of every cold start
    for q in range(wk.shape[0]):
        for j in range(width):
            kept_wk[q, j] = wk[q, lo + j]
    for q in range(totals.shape[0]):
        for j in range(width):
            kept_totals[q, j] = totals[q, lo + j]
    return idle, kept_wk, kept_totals


@njit(cache=True)
def _restore_idle(active: NDArray[np.bool_], wk: NDArray[np.float64],
                  totals: NDArray[np.float64], kept_wk: NDArray[np.float64],
                  kept_totals: NDArray[np.float64], lo: int) -> None:
    """Put back the Wk states and totals of the idle cars (from ``_keep_idle``)."""
    for j in range(kept_wk.shape[1]):
        if not active[lo + j]:
            for q in range(wk.shape[0]):
                wk[q, lo + j] = kept_wk[q, j]
            for q in range(totals.shape[0]):
                totals[q, lo + j] = kept_totals[q, j]


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def advance_block(plant: Plant, cars: Cars, streams: Streams, lo: int, hi: int) -> int:
    """Advance the active cars lo <= i < hi by one control period each: ``substeps`` RK4 steps
    with the command held, the road streams, the reward terms (averaged over the steps) and the
    episode totals (every step). Inactive cars are left as they are, except signal rows 7-13,
    which are recomputed from their unchanged state, and their returns and flags, which read 0.
    Returns how many episodes ended."""
    physics, table = plant.physics, plant.damper_table
    state, command, active, period = cars.state, cars.command, cars.active, cars.period
    signals, returns, flags = cars.signals, cars.returns, cars.flags
    road_state, coefficients, keys = streams.road_state, streams.road_coefficients, streams.road_key
    wk, totals, sections = streams.wk_state, streams.totals, plant.wk_sections
    scratch = streams.scratch
    dt = plant.sim_dt
    n_sub = plant.substeps
    inv_sub = 1.0 / n_sub
    inv_static = 1.0 / plant.static_load
    inv_stroke = 1.0 / plant.stroke
    inv_imax = 1.0 / plant.max_current
    lag = physics.inv_time_constant > 0.0
    idle, kept_wk, kept_totals = _keep_idle(active, wk, totals, lo, hi)
    window = streams.road_window
    if streams.road_table.shape[0] > 1:  # (a single row of zeros: every road is streamed)
        _fill_window(streams.road_table, streams.road_column, window, period, n_sub, lo, hi)
    # Unsigned loop indices: numba then emits no negative-index wraparound, which would keep
    # LLVM from vectorising the loops over cars.
    first = np.uint64(lo)
    last = np.uint64(hi)
    for i in range(first, last):
        on = active[i]
        if not lag:
            state[4, i] = command[i] if on else state[4, i]  # no lag: the command is applied
        for q in range(1 + N_COSTS):
            returns[q, i] = 0.0  # inactive cars report no reward
    for sub in range(n_sub):
        for i in range(first, last):  # straight-line code with selects: vectorised over cars
            on = active[i]
            row = 2 * (period[i] * n_sub + sub)  # half-step index of this RK4 step's start
            key = keys[i]
            h0, v0 = road_state[0, i], road_state[1, i]
            h1, v1 = road_filter_step(h0, v0, coefficients, i, key, row)
            h2, v2 = road_filter_step(h1, v1, coefficients, i, key, row + 1)
            zr0, vr0 = window[2 * sub, 0, i] + h0, window[2 * sub, 1, i] + v0
            zr1, vr1 = window[2 * sub + 1, 0, i] + h1, window[2 * sub + 1, 1, i] + v1
            zr2, vr2 = window[2 * sub + 2, 0, i] + h2, window[2 * sub + 2, 1, i] + v2
            zs, vs, zu, vu, current = state[0, i], state[1, i], state[2, i], state[3, i], state[4, i]
            nzs, nvs, nzu, nvu, ncur = _rk4_step(zs, vs, zu, vu, current, command[i], zr0, vr0,
                                                 zr1, vr1, zr2, vr2, dt, physics, table)
            f_susp, _, f_tire = _forces(nzs, nvs, nzu, nvu, ncur, zr2, vr2, physics, table)
            body_acc = -f_susp * physics.inv_sprung_mass                     # eq. (1)
            deflection = nzs - nzu
            state[0, i] = nzs if on else zs
            state[1, i] = nvs if on else vs
            state[2, i] = nzu if on else zu
            state[3, i] = nvu if on else vu
            state[4, i] = ncur if on else current
            road_state[0, i] = h2 if on else h0
            road_state[1, i] = v2 if on else v0
            tire_load = f_tire * inv_static
            travel = deflection * inv_stroke
            effort = ncur * inv_imax
            returns[1, i] += body_acc * body_acc if on else 0.0  # (x ** 2 would not vectorise)
            returns[2, i] += tire_load * tire_load if on else 0.0
            returns[3, i] += travel * travel if on else 0.0
            returns[4, i] += effort * effort if on else 0.0
            scratch[0, i] = body_acc
            scratch[1, i] = f_tire
            scratch[2, i] = deflection
            scratch[3, i] = ncur
        # episode totals at the physics rate, in narrow loops of their own (with the RK4 step,
        # or all in one, LLVM's alias checks overflow and the loops stay scalar)
        _comfort_totals(sections, wk, totals, scratch, returns, first, last)
        _road_totals(totals, scratch, plant.stroke, plant.static_load, first, last)
        if lag:  # the applied current moves within the period
            _current_totals(totals, scratch, plant.switch_threshold, 1.0, first, last)
    if not lag:  # the current is the command, held: once per period, weighted by the steps
        _current_totals(totals, scratch, plant.switch_threshold, float(n_sub), first, last)
    if idle:
        _restore_idle(active, wk, totals, kept_wk, kept_totals, lo)
    for i in range(first, last):
        _store_state_signals(signals, i, active[i], state[0, i], state[1, i], state[2, i],
                             state[3, i], state[4, i])
    for i in range(first, last):  # every car: see _store_force_signals
        j = 2 * n_sub if active[i] else 0
        zr = window[j, 0, i] + road_state[0, i]
        vr = window[j, 1, i] + road_state[1, i]
        _store_force_signals(signals, i, state[0, i], state[1, i], state[2, i], state[3, i],
                             state[4, i], zr, vr, physics, table)
    ended = 0
    for i in range(first, last):
        on = active[i]
        r0 = -plant.weights[0] * (returns[1, i] * inv_sub)
        r1 = -plant.weights[1] * (returns[2, i] * inv_sub)
        r2 = -plant.weights[2] * (returns[3, i] * inv_sub)
        r3 = -plant.weights[3] * (returns[4, i] * inv_sub)
        r4 = -plant.weights[4] * (returns[5, i] * inv_sub)
        total = r0 + r1 + r2 + r3 + r4
        returns[0, i] = total if on else 0.0
        returns[1, i] = r0 if on else 0.0
        returns[2, i] = r1 if on else 0.0
        returns[3, i] = r2 if on else 0.0
        returns[4, i] = r3 if on else 0.0
        returns[5, i] = r4 if on else 0.0
        # a non-finite state, or a finite one whose weighted cost overflows, ends the episode
        finite = (math.isfinite(state[0, i]) & math.isfinite(state[1, i])
                  & math.isfinite(state[2, i]) & math.isfinite(state[3, i])
                  & math.isfinite(state[4, i]) & math.isfinite(total))
        done = period[i] + 1
        flags[0, i] = (not finite) if on else False
        flags[1, i] = (finite & (done >= plant.max_periods)) if on else False
        period[i] = done if on else period[i]
        ended += (flags[0, i] | flags[1, i]) if on else False
    if plant.observe_wk:
        for q in range(2 * N_WK_SECTIONS):
            for i in range(first, last):
                signals[WK_ROW + q, i] = wk[q, i]
    if plant.preview_points > 0:  # the lead filter one period further, then the preview rows
        reach = plant.preview_stride * plant.preview_points
        for i in range(lo, hi):
            if active[i]:
                now = period[i] * n_sub
                _lead_advance(streams, i, now + reach - n_sub + 1, now + reach)
                _store_preview(signals, streams.preview_ring, i, now, plant.preview_stride,
                               plant.preview_points)
    observe(plant, cars, streams.noise_key, cars.active, lo, hi)
    return ended


@njit(cache=True, inline="always")
def _lead_advance(streams: Streams, i: int, m_first: int, m_last: int) -> None:
    """Car i's road at RK4 steps m_first..m_last into the preview ring: the table plus the
    filter run ahead by the same steps, noise and arithmetic as the car's own stream in
    ``advance_block`` (so the car meets exactly these values ``reach`` steps later)."""
    table, ring = streams.road_table, streams.preview_ring
    column, key = streams.road_column[i], streams.road_key[i]
    coefficients = streams.road_coefficients
    rows = ring.shape[1]
    tabulated = table.shape[0] > 1
    height, velocity = streams.lead_state[0, i], streams.lead_state[1, i]
    for m in range(m_first, m_last + 1):
        height, velocity = road_filter_step(height, velocity, coefficients, i, key, 2 * m - 2)
        height, velocity = road_filter_step(height, velocity, coefficients, i, key, 2 * m - 1)
        table_height = table[2 * m, 0, column] if tabulated else 0.0
        table_velocity = table[2 * m, 1, column] if tabulated else 0.0
        ring[0, m % rows, i] = table_height + height
        ring[1, m % rows, i] = table_velocity + velocity
    streams.lead_state[0, i] = height
    streams.lead_state[1, i] = velocity


@njit(cache=True, inline="always")
def _store_preview(signals: NDArray[np.float64], ring: NDArray[np.float64], i: int, now: int,
                   stride: int, points: int) -> None:
    """Signal rows PREVIEW_ROW..: car i's road height, then velocity, at RK4 steps
    now + j stride, j = 1..points (read from the ring)."""
    rows = ring.shape[1]
    for j in range(points):
        m = (now + (j + 1) * stride) % rows
        signals[PREVIEW_ROW + j, i] = ring[0, m, i]
        signals[PREVIEW_ROW + points + j, i] = ring[1, m, i]


@njit(cache=True)
def start_preview(plant: Plant, cars: Cars, streams: Streams, reset: NDArray[np.intp]) -> None:
    """Fill the preview ring of the ``reset`` cars (at step 0, their road stream started) up
    to the farthest preview point, and their preview signal rows."""
    reach = plant.preview_stride * plant.preview_points
    table, ring = streams.road_table, streams.preview_ring
    for i in reset:
        streams.lead_state[0, i] = streams.road_state[0, i]
        streams.lead_state[1, i] = streams.road_state[1, i]
        column = streams.road_column[i]
        ring[0, 0, i] = table[0, 0, column] + streams.road_state[0, i]
        ring[1, 0, i] = table[0, 1, column] + streams.road_state[1, i]
        _lead_advance(streams, i, 1, reach)
        _store_preview(cars.signals, ring, i, 0, plant.preview_stride, plant.preview_points)


@njit(cache=True, inline="always")
def observe(plant: Plant, cars: Cars, noise_key: NDArray[np.uint64], active: NDArray[np.bool_],
            lo: int, hi: int) -> None:
    """The observation rows lo..hi: the observed signal rows, plus each column's noise std
    times a unit-variance deviate of the car's noise stream (counter: period x column); zeros
    for the cars not ``active``."""
    observed, observation, signals = cars.observation_index, cars.observation, cars.signals
    k = observed.size
    for i in range(lo, hi):
        for q in range(k):
            observation[i, q] = signals[observed[q], i] if active[i] else 0.0
    if plant.noisy:
        noise = plant.observation_noise
        for i in range(lo, hi):
            if active[i]:
                base = cars.period[i] * k
                for q in range(k):
                    deviate, _ = road_noise(noise_key[i], base + q)
                    observation[i, q] = signals[observed[q], i] + noise[q] * deviate


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=os.cpu_count() or 1,
                                   thread_name_prefix="mr-suspension-kernel")
    return _POOL


def advance(plant: Plant, cars: Cars, streams: Streams, parallel: bool = False,
            block: Callable[..., int] | None = None) -> int:
    """One control period for every active car; returns how many episodes ended. With
    ``parallel`` and at least PARALLEL_THRESHOLD cars, one block of cars per core runs on a
    thread of its own (the kernel releases the GIL; blocks write disjoint columns): faster on
    an idle machine, much slower when other processes compete for the cores. ``block``: the
    ``compiled_block`` of these bundles, if the caller keeps it (their types never change)."""
    n = cars.state.shape[1]
    block = compiled_block(plant, cars, streams) if block is None else block
    if parallel and n >= PARALLEL_THRESHOLD:
        workers = min(os.cpu_count() or 1, n // BLOCK) or 1
        edges = np.linspace(0, n, workers + 1).astype(int).tolist()
        jobs = [_pool().submit(block, plant, cars, streams, lo, hi)
                for lo, hi in zip(edges[:-1], edges[1:])]
        return sum(job.result() for job in jobs)
    return block(plant, cars, streams, 0, n)


def compiled_block(plant: Plant, cars: Cars, streams: Streams) -> Callable[..., int]:
    """The compiled ``advance_block`` for these bundles' types: calling it skips numba's
    type resolution of the named tuples, several microseconds a call (the single env's step)."""
    return compiled_entry(advance_block, plant, cars, streams, 0, 0)


def compiled_entry(dispatcher: Any, *args: Any) -> Callable[..., Any]:
    """The compiled entry point of numba ``dispatcher`` for the types of ``args``."""
    signature = tuple(dispatcher.typeof_pyval(value) for value in args)
    key = (dispatcher, signature)
    entry = _ENTRIES.get(key)
    if entry is None:
        # Eight doubles per vector iteration (two 256-bit registers): measured about 1.3 x
        # faster than LLVM's own choice for the quarter car's kernel. Set only while it
        # compiles, so other numba code in the process compiles as it would anyway.
        llvm.set_option("", "-force-vector-width=8")
        try:
            with _quiet_stderr():  # LLVM remarks on the loops it cannot vectorise at width 8
                dispatcher.compile(signature)
        finally:
            llvm.set_option("", "-force-vector-width=0")  # 0: LLVM's own choice again
        entry = _ENTRIES[key] = dispatcher.overloads[signature].entry_point
    return entry


_ENTRIES: dict[tuple, Callable[..., Any]] = {}


@contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence file descriptor 2 (where LLVM writes its remarks); Python exceptions pass."""
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
