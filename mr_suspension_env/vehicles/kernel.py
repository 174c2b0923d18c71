"""The vehicle batch kernel: one control period of n vehicles of any corner count.

State of each vehicle (rows of an array of shape (6 + 3 corners, n), the batch last):

    body_pos z [m], body_vel z' [m/s], pitch theta [rad], pitch_rate, roll phi [rad], roll_rate,
    then per corner c: wheel_pos z_u [m], wheel_vel z_u' [m/s], current I [A]

(a vehicle without pitch or roll keeps those rows at zero: its inverse inertia is 0). Each
corner's strut and tyre are the quarter car's (``dynamics._forces``, the one implementation of
eq. (1)-(3) forces) acting at z_c = z - x_c theta + y_c phi; the body follows
M q'' = sum_c J_c^T F_c with J_c = [1, -x_c, y_c] (``vehicles.params``). Fixed-step RK4 with
the road at its nodes t, t + dt/2, t + dt from each car's table (rows on the half-step grid,
one column per corner, each sampled at its axle's position). The derivative at the end of a
step is the next step's first stage within a period (same state, road node and command).

Comfort is accumulated at the physics rate: the seat's vertical acceleration through Wk, the
pitch and roll accelerations through We, combined with ISO 2631-1's factors into a_v.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..dynamics import N_COSTS, N_SIGNALS, Physics, _forces
from ..kernel import N_WK_SECTIONS, _biquad, _keep_idle, _restore_idle, observe
from ..road_filter import road_noise

__all__ = ["VehiclePlant", "VehicleCars", "VehicleStreams", "BODY_STATES", "CORNER_STATES",
           "BODY_SIGNALS", "VEHICLE_TOTALS", "CORNER_TOTALS", "N_FILTERS", "advance_vehicles",
           "store_signals"]

BODY_STATES: tuple[str, ...] = ("body_pos", "body_vel", "pitch", "pitch_rate", "roll", "roll_rate")
CORNER_STATES: tuple[str, ...] = ("wheel_pos", "wheel_vel", "current")
N_BODY = len(BODY_STATES)

#: Body signal rows of ``VehicleCars.signals`` (then N_SIGNALS rows per corner, in
#: dynamics.SIGNAL_NAMES order, the corner's own quarter-car signals; ``body_pos`` etc. there
#: are the body at the corner), then the comfort filter states, then the preview.
BODY_SIGNALS: tuple[str, ...] = (
    "heave", "heave_rate", "heave_acc",   # z [m], z' [m/s], z'' [m/s^2] at the centre of gravity
    "pitch", "pitch_rate", "pitch_acc",   # theta [rad], [rad/s], [rad/s^2] (nose down +)
    "roll", "roll_rate", "roll_acc",      # phi [rad], [rad/s], [rad/s^2] (right side down +)
    "seat_acc",                           # vertical acceleration at the seat [m/s^2]
)
N_BODY_SIGNALS = len(BODY_SIGNALS)
N_FILTERS = 3  # Wk (seat, vertical), We (pitch), We (roll): four sections, two states each

#: Episode totals of the body (rows of ``VehicleStreams.totals``), then CORNER_TOTALS per corner.
VEHICLE_TOTALS: tuple[str, ...] = (
    "acc_sq",      # sum (seat z'')^2 [m^2/s^4]
    "acc_peak",    # max |seat z''| [m/s^2]
    "acc_w_sq",    # sum a_wz^2, Wk-weighted seat z'' [m^2/s^4]
    "pitch_w_sq",  # sum (We-weighted pitch acceleration)^2 [rad^2/s^4]
    "roll_w_sq",   # sum (We-weighted roll acceleration)^2 [rad^2/s^4]
    "a_v_sq",      # sum a_v^2 = a_wz^2 + (k_pitch a_wpitch)^2 + (k_roll a_wroll)^2 [m^2/s^4]
    "vdv_z",       # sum a_wz^4
    "vdv_pitch",   # sum (k_pitch a_wpitch)^4
    "vdv_roll",    # sum (k_roll a_wroll)^4
)
CORNER_TOTALS: tuple[str, ...] = (
    "tire", "tire_sq", "lift_off", "deflection_sq", "deflection_peak", "stroke_hits", "outside",
    "current_abs", "current_sq")
N_VEHICLE_TOTALS = len(VEHICLE_TOTALS)
N_CORNER_TOTALS = len(CORNER_TOTALS)


class VehiclePlant(NamedTuple):
    """Constants of one vehicle task (SI units)."""

    corner_physics: NDArray[np.float64]  # (c, len(Physics)) each corner's Physics fields
    corner_x: NDArray[np.float64]        # (c,) [m] ahead of the centre of gravity
    corner_y: NDArray[np.float64]        # (c,) [m] left of it
    inv_mass: float                      # 1 / m_s [1/kg]
    inv_pitch: float                     # 1 / I_pitch [1/(kg m^2)] (0: no pitch)
    inv_roll: float                      # 1 / I_roll (0: no roll)
    seat_x: float                        # [m]
    seat_y: float                        # [m]
    damper_table: NDArray[np.float64]
    static_load: NDArray[np.float64]     # (c,) static tyre loads [N]
    stroke: NDArray[np.float64]          # (c,) [m]
    max_current: float                   # [A]
    weights: NDArray[np.float64]         # reward weights, COST_NAMES order
    sections: NDArray[np.float64]        # (N_FILTERS, N_WK_SECTIONS, 6): Wk, We, We at sim_dt
    comfort_factors: NDArray[np.float64]  # (N_FILTERS,) 1, k_pitch, k_roll [m/rad]
    sim_dt: float
    substeps: int
    max_periods: int
    observe_filters: bool                # copy the filter states into their signal rows
    lead_corners: NDArray[np.intp]       # the front corner of each track (preview source)
    preview_stride: int                  # RK4 steps between preview points
    preview_points: int
    observation_noise: NDArray[np.float64]
    noisy: bool
    # streamed ISO 8608 roads (vehicles.streams); unused with tabulated roads
    streamed: bool
    stream_phi: NDArray[np.float64]      # (3, 3) one half-step of the augmented shaping filter
    stream_noise: NDArray[np.float64]    # (3, 3) Cholesky factor of its noise
    stream_outputs: NDArray[np.float64]  # (streams, 2, 3) height and velocity of each stream
    stream_mix: NDArray[np.float64]      # (tracks, streams) the tracks from the streams
    corner_track: NDArray[np.intp]       # (c,) each corner's track
    corner_shift: NDArray[np.int64]      # (c,) whole half-steps of its delay behind the front
    corner_hermite: NDArray[np.float64]  # (c, 8) Hermite weights of the delay's fraction
    stream_origin: int                   # ring index of the front axle at t = 0
    half_step: float                     # sim_dt / 2 [s]


class VehicleCars(NamedTuple):
    """Run-time arrays of n vehicles, batch last except ``observation`` (n, k)."""

    state: NDArray[np.float64]           # (6 + 3 c, n)
    command: NDArray[np.float64]         # (c, n) current held over the period [A]
    active: NDArray[np.bool_]
    period: NDArray[np.int64]
    signals: NDArray[np.float64]         # (rows, n), see BODY_SIGNALS
    returns: NDArray[np.float64]         # (1 + N_COSTS, n)
    flags: NDArray[np.bool_]             # (2, n) terminated, truncated
    observation: NDArray[np.float32]     # (n, k)
    observation_index: NDArray[np.intp]  # (k,)


class VehicleStreams(NamedTuple):
    """Per-vehicle roads, integration scratch and episode accumulators."""

    road_table: NDArray[np.float64]      # (rows, 2, c, n) road height, velocity per corner
    road_window: NDArray[np.float64]     # (2 substeps + 1, 2, c, n) the table over the period
    stages: NDArray[np.float64]          # (5, 6 + 3 c, n) RK4 stages and the trial state
    corner_out: NDArray[np.float64]      # (4, c, n) tyre force, damper force, wheel acc and
                                         #   strut force on the body (down) of a stage
    scratch: NDArray[np.float64]         # (4, n) per-step intermediates of the totals
    filter_state: NDArray[np.float64]    # (N_FILTERS, 2 N_WK_SECTIONS, n) Wk, We, We states
    totals: NDArray[np.float64]          # (N_VEHICLE_TOTALS + N_CORNER_TOTALS c, n)
    noise_key: NDArray[np.uint64]        # (n,)
    stream_state: NDArray[np.float64]    # (streams, 3, n) filter states at stream_index
    stream_key: NDArray[np.uint64]       # (streams, n) noise keys
    stream_index: NDArray[np.int64]      # (n,) the last generated sample
    ring: NDArray[np.float64]            # (rows, 2, tracks, n) track heights and velocities


@njit(cache=True, inline="always")
def _physics(plant: VehiclePlant, c: int) -> Physics:
    """Corner c's quarter-car constants (rows of an array: one compiled kernel for every
    number of corners)."""
    p = plant.corner_physics
    return Physics(p[c, 0], p[c, 1], p[c, 2], p[c, 3], p[c, 4], p[c, 5], p[c, 6], p[c, 7], p[c, 8])


# The parts of a period are separate compiled functions (not inlined into advance_vehicles):
# inlined, the kernel took minutes to compile.

@njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _stage(plant: VehiclePlant, x: NDArray[np.float64], command: NDArray[np.float64],
           window: NDArray[np.float64], node: int, out: NDArray[np.float64],
           corner_out: NDArray[np.float64], lo: int, hi: int) -> None:
    """out[:, i] = the time derivative of state x[:, i] with the road of row ``node`` of the
    period's road window; corner_out gets each corner's tyre force, damper force, wheel
    acceleration and strut force."""
    for i in range(np.uint64(lo), np.uint64(hi)):
        out[1, i] = 0.0
        out[3, i] = 0.0
        out[5, i] = 0.0
    # three narrow loops per corner: with every store in one loop LLVM's alias checks overflow
    # and the loop stays scalar (measured 4.5 x slower)
    for c in range(plant.corner_x.size):
        physics = _physics(plant, c)
        xc, yc = plant.corner_x[c], plant.corner_y[c]
        r = N_BODY + 3 * c
        for i in range(np.uint64(lo), np.uint64(hi)):
            zc = x[0, i] - xc * x[2, i] + yc * x[4, i]   # z_c = z - x_c theta + y_c phi
            vc = x[1, i] - xc * x[3, i] + yc * x[5, i]
            f_susp, f_damper, f_tire = _forces(zc, vc, x[r, i], x[r + 1, i], x[r + 2, i],
                                               window[node, 0, c, i], window[node, 1, c, i],
                                               physics, plant.damper_table)
            corner_out[0, c, i] = f_tire
            corner_out[1, c, i] = f_damper
            corner_out[3, c, i] = f_susp
        inv_unsprung = physics.inv_unsprung_mass
        inv_tau = physics.inv_time_constant
        for i in range(np.uint64(lo), np.uint64(hi)):
            f_susp = corner_out[3, c, i]
            wheel_acc = (f_susp + corner_out[0, c, i]) * inv_unsprung      # eq. (2)
            corner_out[2, c, i] = wheel_acc
            out[r + 1, i] = wheel_acc
            out[1, i] -= f_susp              # the strut pushes the body up by -f_susp
            out[3, i] += xc * f_susp         # J_c^T: pitch moment -x_c F_c
            out[5, i] -= yc * f_susp         # roll moment y_c F_c
        for i in range(np.uint64(lo), np.uint64(hi)):
            out[r, i] = x[r + 1, i]
            out[r + 2, i] = (command[c, i] - x[r + 2, i]) * inv_tau
    for i in range(np.uint64(lo), np.uint64(hi)):
        out[0, i] = x[1, i]
        out[1, i] *= plant.inv_mass          # eq. (1) for the body: M q'' = sum J^T F
        out[2, i] = x[3, i]
        out[3, i] *= plant.inv_pitch
        out[4, i] = x[5, i]
        out[5, i] *= plant.inv_roll


@njit(cache=True)
def _fill_window(table: NDArray[np.float64], window: NDArray[np.float64],
                 period: NDArray[np.int64], active: NDArray[np.bool_], n_sub: int, lo: int,
                 hi: int) -> None:
    """Copy each active car's road over its coming period (half-steps 0 .. 2 n_sub) into
    ``window``, so that the stages read contiguous rows although the cars may be at different
    periods (an idle car's period may have run out of its table: it reads row 0)."""
    for j in range(window.shape[0]):
        for c in range(window.shape[2]):
            for i in range(np.uint64(lo), np.uint64(hi)):
                row = 2 * period[i] * n_sub + j if active[i] else 0
                window[j, 0, c, i] = table[row, 0, c, i]
                window[j, 1, c, i] = table[row, 1, c, i]


@njit(cache=True)
def generate_streams(plant: VehiclePlant, streams: VehicleStreams, i: int, upto: int) -> None:
    """Car i's road streams up to sample ``upto``: the augmented filter one half-step at a
    time (``_stream_step``), each sample's tracks into the ring."""
    state = streams.stream_state
    k = streams.stream_index[i]
    while k < upto:
        for st in range(state.shape[0]):
            n0, n1, n2 = _stream_step(plant, streams, st, i, k)
            state[st, 0, i], state[st, 1, i], state[st, 2, i] = n0, n1, n2
        k += 1
        write_tracks(plant, streams, i, k)
    streams.stream_index[i] = k


@njit(cache=True, inline="always")
def _stream_step(plant: VehiclePlant, streams: VehicleStreams, st: int, i: int, k: int
                 ) -> tuple[float, float, float]:
    """Stream st of car i from sample k to k + 1: Phi x + L xi, xi = road_noise(key, 2 k) and
    the first deviate of road_noise(key, 2 k + 1) (drawn only where w has noise of its own)."""
    phi, noise, state = plant.stream_phi, plant.stream_noise, streams.stream_state
    x0, x1, x2 = state[st, 0, i], state[st, 1, i], state[st, 2, i]
    key = streams.stream_key[st, i]
    xi0, xi1 = road_noise(key, 2 * k)
    xi2 = road_noise(key, 2 * k + 1)[0] if noise[2, 2] != 0.0 else 0.0
    n0 = phi[0, 0] * x0 + phi[0, 1] * x1 + phi[0, 2] * x2 + noise[0, 0] * xi0
    n1 = phi[1, 0] * x0 + phi[1, 1] * x1 + phi[1, 2] * x2 + noise[1, 0] * xi0 + noise[1, 1] * xi1
    n2 = (phi[2, 0] * x0 + phi[2, 1] * x1 + phi[2, 2] * x2 + noise[2, 0] * xi0 + noise[2, 1] * xi1
          + noise[2, 2] * xi2)
    return n0, n1, n2


@njit(cache=True, inline="always")
def write_tracks(plant: VehiclePlant, streams: VehicleStreams, i: int, k: int) -> None:
    """Ring row k mod rows: each track's height and velocity from the streams' states."""
    ring, state, outputs, mix = streams.ring, streams.stream_state, plant.stream_outputs, plant.stream_mix
    row = k & (ring.shape[0] - 1)  # (a power-of-two ring)
    for t in range(mix.shape[0]):
        height, velocity = 0.0, 0.0
        for st in range(mix.shape[1]):
            x0, x1, x2 = state[st, 0, i], state[st, 1, i], state[st, 2, i]
            height += mix[t, st] * (outputs[st, 0, 0] * x0 + outputs[st, 0, 1] * x1 + outputs[st, 0, 2] * x2)
            velocity += mix[t, st] * (outputs[st, 1, 0] * x0 + outputs[st, 1, 1] * x1 + outputs[st, 1, 2] * x2)
        ring[row, 0, t, i] = height
        ring[row, 1, t, i] = velocity


@njit(cache=True, inline="always")
def _corner_road(plant: VehiclePlant, ring: NDArray[np.float64], c: int, i: int, front: int
                 ) -> tuple[float, float]:
    """Corner c's road height and velocity when the front axle is at ring sample ``front``:
    the Hermite interpolant of its track at front - (its delay) / half_step."""
    mask = ring.shape[0] - 1  # (a power-of-two ring)
    t, m, w = plant.corner_track[c], plant.corner_shift[c], plant.corner_hermite[c]
    i1 = (front - m) & mask
    i0 = (front - m - 1) & mask
    h = plant.half_step
    z0, v0, z1, v1 = ring[i0, 0, t, i], h * ring[i0, 1, t, i], ring[i1, 0, t, i], h * ring[i1, 1, t, i]
    height = w[0] * z0 + w[1] * v0 + w[2] * z1 + w[3] * v1
    velocity = (w[4] * z0 + w[5] * v0 + w[6] * z1 + w[7] * v1) / h
    return height, velocity


@njit(cache=True)
def _stream_window(plant: VehiclePlant, period: NDArray[np.int64], active: NDArray[np.bool_],
                   streams: VehicleStreams, window: NDArray[np.float64], lo: int, hi: int) -> None:
    """The coming period's road at every corner of each active car, from its streams (generated
    ahead to the preview's reach)."""
    n_sub = plant.substeps
    ahead = 2 * n_sub + 2 * plant.preview_stride * plant.preview_points
    _generate_block(plant, period, active, streams, ahead, lo, hi)
    ring = streams.ring
    mask = ring.shape[0] - 1
    h = plant.half_step
    for c in range(plant.corner_x.size):
        t, m = plant.corner_track[c], plant.corner_shift[c]
        w0, w1, w2, w3 = (plant.corner_hermite[c, 0], plant.corner_hermite[c, 1], plant.corner_hermite[c, 2],
                          plant.corner_hermite[c, 3])
        w4, w5, w6, w7 = (plant.corner_hermite[c, 4], plant.corner_hermite[c, 5], plant.corner_hermite[c, 6],
                          plant.corner_hermite[c, 7])
        front_wheel = m == 0 and w2 == 1.0
        for i in range(lo, hi):
            if not active[i]:
                continue
            front = plant.stream_origin + 2 * period[i] * n_sub
            for j in range(2 * n_sub + 1):
                i1 = (front + j - m) & mask
                if front_wheel:
                    window[j, 0, c, i] = ring[i1, 0, t, i]
                    window[j, 1, c, i] = ring[i1, 1, t, i]
                else:  # the Hermite interpolant between samples i0 and i1 (as _corner_road)
                    i0 = (front + j - m - 1) & mask
                    z0, v0, z1, v1 = ring[i0, 0, t, i], h * ring[i0, 1, t, i], ring[i1, 0, t, i], h * ring[i1, 1, t, i]
                    window[j, 0, c, i] = w0 * z0 + w1 * v0 + w2 * z1 + w3 * v1
                    window[j, 1, c, i] = (w4 * z0 + w5 * v0 + w6 * z1 + w7 * v1) / h


@njit(cache=True)
def _generate_block(plant: VehiclePlant, period: NDArray[np.int64], active: NDArray[np.bool_],
                    streams: VehicleStreams, ahead: int, lo: int, hi: int) -> None:
    """Each active car's streams up to its front axle's sample of this period plus ``ahead``:
    at most 2 substeps samples a car (one period), stepped for all cars at once in loops that
    vectorise (the filter and its counter-based noise), then copied into each car's ring rows
    (a car just reset already has them: it steps none)."""
    state = streams.stream_state
    outputs, mix, ring = plant.stream_outputs, plant.stream_mix, streams.ring
    steps = 2 * plant.substeps
    mask = ring.shape[0] - 1
    count = np.zeros(hi, dtype=np.int64)
    for i in range(lo, hi):
        wanted = plant.stream_origin + 2 * period[i] * plant.substeps + ahead - streams.stream_index[i]
        if active[i] and wanted > steps:  # (cannot happen between resets; kept exact anyway)
            generate_streams(plant, streams, i, streams.stream_index[i] + wanted - steps)
            wanted = steps
        count[i] = wanted if active[i] and wanted > 0 else 0
    first, last = np.uint64(lo), np.uint64(hi)
    generated = np.empty((steps, 2, mix.shape[0], hi))
    for q in range(steps):
        for st in range(state.shape[0]):
            for i in range(first, last):
                on = q < count[i]
                n0, n1, n2 = _stream_step(plant, streams, st, i, streams.stream_index[i] + q)
                state[st, 0, i] = n0 if on else state[st, 0, i]
                state[st, 1, i] = n1 if on else state[st, 1, i]
                state[st, 2, i] = n2 if on else state[st, 2, i]
        for t in range(mix.shape[0]):
            for i in range(first, last):
                height, velocity = 0.0, 0.0
                for st in range(mix.shape[1]):
                    x0, x1, x2 = state[st, 0, i], state[st, 1, i], state[st, 2, i]
                    height += mix[t, st] * (outputs[st, 0, 0] * x0 + outputs[st, 0, 1] * x1 + outputs[st, 0, 2] * x2)
                    velocity += mix[t, st] * (outputs[st, 1, 0] * x0 + outputs[st, 1, 1] * x1
                                              + outputs[st, 1, 2] * x2)
                generated[q, 0, t, i] = height
                generated[q, 1, t, i] = velocity
    for i in range(lo, hi):
        for q in range(count[i]):
            row = (streams.stream_index[i] + q + 1) & mask
            for t in range(mix.shape[0]):
                ring[row, 0, t, i] = generated[q, 0, t, i]
                ring[row, 1, t, i] = generated[q, 1, t, i]
        streams.stream_index[i] += count[i]


# The totals loops are narrow, each touching few arrays and updating every car of the block
# without selects: with more arrays per loop LLVM's run-time alias checks overflow and the loop
# stays scalar (measured 9 x slower); ``advance_vehicles`` puts idle cars' totals back.

@njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _comfort_totals(plant: VehiclePlant, derivative: NDArray[np.float64], filters: NDArray[np.float64],
                    totals: NDArray[np.float64], returns: NDArray[np.float64],
                    scratch: NDArray[np.float64], lo: int, hi: int) -> None:
    """The seat's vertical acceleration through Wk, pitch and roll accelerations through We
    (rows 1, 3, 5 of the state derivative), a_v^2 (ISO 2631-1 factors), their totals and the
    comfort reward terms."""
    sections = plant.sections
    wk, we_pitch, we_roll = sections[0], sections[1], sections[2]
    state_z, state_pitch, state_roll = filters[0], filters[1], filters[2]
    first, last = np.uint64(lo), np.uint64(hi)
    for i in range(first, last):
        seat_acc = derivative[1, i] - plant.seat_x * derivative[3, i] + plant.seat_y * derivative[5, i]
        a_z = _biquad(wk, 0, state_z, i, seat_acc)
        a_z = _biquad(wk, 1, state_z, i, a_z)
        a_z = _biquad(wk, 2, state_z, i, a_z)
        scratch[0, i] = _biquad(wk, 3, state_z, i, a_z)
        scratch[3, i] = seat_acc
    for i in range(first, last):  # (We's fourth section is 1)
        w = _biquad(we_pitch, 0, state_pitch, i, derivative[3, i])
        w = _biquad(we_pitch, 1, state_pitch, i, w)
        scratch[1, i] = _biquad(we_pitch, 2, state_pitch, i, w)
    for i in range(first, last):
        w = _biquad(we_roll, 0, state_roll, i, derivative[5, i])
        w = _biquad(we_roll, 1, state_roll, i, w)
        scratch[2, i] = _biquad(we_roll, 2, state_roll, i, w)
    k_pitch, k_roll = plant.comfort_factors[1], plant.comfort_factors[2]
    for i in range(first, last):
        a_z, w_pitch, w_roll, seat_acc = scratch[0, i], scratch[1, i], scratch[2, i], scratch[3, i]
        a_pitch = k_pitch * w_pitch
        a_roll = k_roll * w_roll
        a_z2 = a_z * a_z
        a_p2 = a_pitch * a_pitch
        a_r2 = a_roll * a_roll
        a_v_sq = a_z2 + a_p2 + a_r2                  # a_v^2 = sum (k_j a_wj)^2, ISO 2631-1
        totals[0, i] += seat_acc * seat_acc
        totals[1, i] = max(totals[1, i], abs(seat_acc))
        totals[2, i] += a_z2
        totals[3, i] += w_pitch * w_pitch
        totals[4, i] += w_roll * w_roll
        totals[5, i] += a_v_sq
        totals[6, i] += a_z2 * a_z2
        totals[7, i] += a_p2 * a_p2
        totals[8, i] += a_r2 * a_r2
        returns[1, i] += seat_acc * seat_acc
        returns[5, i] += a_v_sq


@njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _corner_totals(plant: VehiclePlant, c: int, state: NDArray[np.float64],
                   corner_out: NDArray[np.float64], totals: NDArray[np.float64],
                   returns: NDArray[np.float64], scratch: NDArray[np.float64], inv_corners: float,
                   lo: int, hi: int) -> None:
    """Corner c's tyre force, deflection and current: totals and its share of the road-holding,
    working-space and effort terms (the means over the corners)."""
    r = N_BODY + 3 * c
    t = N_VEHICLE_TOTALS + N_CORNER_TOTALS * c
    xc, yc = plant.corner_x[c], plant.corner_y[c]
    stroke = plant.stroke[c]
    static_load = plant.static_load[c]
    tire_scale = inv_corners / (static_load * static_load)
    travel_scale = inv_corners / (stroke * stroke)
    effort_scale = inv_corners / (plant.max_current * plant.max_current)
    first, last = np.uint64(lo), np.uint64(hi)
    for i in range(first, last):
        f_tire = corner_out[0, c, i]
        totals[t, i] += f_tire
        totals[t + 1, i] += f_tire * f_tire
        totals[t + 2, i] += 1.0 if static_load + f_tire <= 0.0 else 0.0
        returns[2, i] += f_tire * f_tire * tire_scale      # (tyre force / static load)^2
    for i in range(first, last):
        scratch[0, i] = state[0, i] - xc * state[2, i] + yc * state[4, i] - state[r, i]
    for i in range(first, last):
        deflection = scratch[0, i]
        abs_defl = abs(deflection)
        outside = 1.0 if abs_defl >= stroke else 0.0
        totals[t + 3, i] += deflection * deflection
        totals[t + 4, i] = max(totals[t + 4, i], abs_defl)
        totals[t + 5, i] += outside * (1.0 - totals[t + 6, i])
        totals[t + 6, i] = outside
        returns[3, i] += deflection * deflection * travel_scale
    for i in range(first, last):
        current = state[r + 2, i]
        totals[t + 7, i] += abs(current)
        totals[t + 8, i] += current * current
        returns[4, i] += current * current * effort_scale


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def advance_vehicles(plant: VehiclePlant, cars: VehicleCars, streams: VehicleStreams,
                     lo: int, hi: int) -> int:
    """Advance the active vehicles lo <= i < hi by one control period: ``substeps`` RK4 steps
    with the commands held, the reward terms (averaged over the steps) and the episode totals
    (every step). Inactive vehicles keep their state; their returns and flags read 0. Returns
    how many episodes ended."""
    state, command, active, period = cars.state, cars.command, cars.active, cars.period
    returns, flags = cars.returns, cars.flags
    table, totals, filters = streams.road_table, streams.totals, streams.filter_state
    k1, k2, k3, k4, trial = (streams.stages[0], streams.stages[1], streams.stages[2],
                             streams.stages[3], streams.stages[4])
    corner_out, scratch = streams.corner_out, streams.scratch
    n_corners = plant.corner_x.size
    n_state = state.shape[0]
    dt, n_sub = plant.sim_dt, plant.substeps
    h2, w6 = 0.5 * dt, dt / 6.0
    inv_sub = 1.0 / n_sub
    inv_corners = 1.0 / n_corners
    flat_filters = filters.reshape((filters.shape[0] * filters.shape[1], filters.shape[2]))
    idle, kept_filters, kept_totals = _keep_idle(active, flat_filters, totals, lo, hi)
    window = streams.road_window
    if plant.streamed:
        _stream_window(plant, period, active, streams, window, lo, hi)
    else:
        _fill_window(table, window, period, active, n_sub, lo, hi)
    for c in range(n_corners):
        if plant.corner_physics[c, 8] == 0.0:  # no lag (1 / tau = 0): the command is applied
            r = N_BODY + 3 * c + 2
            for i in range(np.uint64(lo), np.uint64(hi)):
                state[r, i] = command[c, i] if active[i] else state[r, i]
    for q in range(1 + N_COSTS):
        for i in range(np.uint64(lo), np.uint64(hi)):
            returns[q, i] = 0.0
    # np.int64 / np.bool_ arguments, not literals: numba compiles a callee once per literal value
    _stage(plant, state, command, window, np.int64(0), k1, corner_out, lo, hi)
    for sub in range(n_sub):
        for j in range(n_state):
            for i in range(np.uint64(lo), np.uint64(hi)):
                trial[j, i] = state[j, i] + h2 * k1[j, i]
        _stage(plant, trial, command, window, 2 * sub + 1, k2, corner_out, lo, hi)
        for j in range(n_state):
            for i in range(np.uint64(lo), np.uint64(hi)):
                trial[j, i] = state[j, i] + h2 * k2[j, i]
        _stage(plant, trial, command, window, 2 * sub + 1, k3, corner_out, lo, hi)
        for j in range(n_state):
            for i in range(np.uint64(lo), np.uint64(hi)):
                trial[j, i] = state[j, i] + dt * k3[j, i]
        _stage(plant, trial, command, window, 2 * sub + 2, k4, corner_out, lo, hi)
        for j in range(n_state):
            for i in range(np.uint64(lo), np.uint64(hi)):
                step = state[j, i] + w6 * (k1[j, i] + 2.0 * k2[j, i] + 2.0 * k3[j, i] + k4[j, i])
                state[j, i] = step if active[i] else state[j, i]
        # the derivative at the new state (and road node 2): the signals of this physics step,
        # and the first stage of the next
        _stage(plant, state, command, window, 2 * sub + 2, k1, corner_out, lo, hi)
        # episode totals and reward terms of every car of the block (narrow loops, without
        # selects, that vectorise over the cars; the idle cars' are put back below)
        _comfort_totals(plant, k1, filters, totals, returns, scratch, lo, hi)
        for c in range(n_corners):
            _corner_totals(plant, c, state, corner_out, totals, returns, scratch, inv_corners, lo, hi)
    if idle:
        _restore_idle(active, flat_filters, totals, kept_filters, kept_totals, lo)
    ended = 0
    for i in range(np.uint64(lo), np.uint64(hi)):
        on = active[i]
        total = 0.0
        for q in range(N_COSTS):
            term = -plant.weights[q] * (returns[1 + q, i] * inv_sub)
            returns[1 + q, i] = term if on else 0.0
            total += term
        returns[0, i] = total if on else 0.0
        finite = math.isfinite(total)
        for j in range(n_state):
            finite &= math.isfinite(state[j, i])
        done = period[i] + 1
        flags[0, i] = (not finite) if on else False
        flags[1, i] = (finite & (done >= plant.max_periods)) if on else False
        period[i] = done if on else period[i]
        ended += (flags[0, i] | flags[1, i]) if on else False
    # the last stage was at the new state and road: the signals of the active vehicles
    _write_signals(plant, cars, streams, k1, window[2 * n_sub], active, np.bool_(True), lo, hi)
    observe(plant, cars, streams.noise_key, cars.active, lo, hi)
    return ended


@njit(cache=True)
def store_signals(plant: VehiclePlant, cars: VehicleCars, streams: VehicleStreams, lo: int,
                  hi: int) -> None:
    """Every signal row of vehicles lo..hi at their present state and road (after a reset)."""
    table = streams.road_table
    # the road now, in the window's first row (the whole window and its row passed as
    # advance_vehicles passes them: the same compiled _stage and _write_signals serve both)
    window = streams.road_window
    for c in range(plant.corner_x.size):
        for i in range(np.uint64(lo), np.uint64(hi)):
            row = 2 * cars.period[i] * plant.substeps
            window[0, 0, c, i] = table[row, 0, c, i]
            window[0, 1, c, i] = table[row, 1, c, i]
    derivative = streams.stages[0]
    _stage(plant, cars.state, cars.command, window, np.int64(0), derivative, streams.corner_out, lo, hi)
    _write_signals(plant, cars, streams, derivative, window[0], cars.active, np.bool_(False), lo, hi)


@njit(cache=True, fastmath={"contract"}, error_model="numpy")
def _write_signals(plant: VehiclePlant, cars: VehicleCars, streams: VehicleStreams,
                   derivative: NDArray[np.float64], road: NDArray[np.float64],
                   active: NDArray[np.bool_], only_active: bool, lo: int, hi: int) -> None:
    """The signal rows from the state, its ``derivative`` (with ``streams.corner_out``) and the
    ``road`` (2, corners, n) under the wheels now, for every vehicle or ``only_active`` ones."""
    state, signals, table = cars.state, cars.signals, streams.road_table
    n_corners = plant.corner_x.size
    # row by row, the cars contiguous (a car at a time would touch every row's cache line)
    for q in range(N_BODY):  # the body's state rows, then (below) its accelerations
        row = q + q // 2
        for i in range(np.uint64(lo), np.uint64(hi)):
            on = active[i] or not only_active
            signals[row, i] = state[q, i] if on else signals[row, i]
    for q in range(3):
        row = 3 * q + 2
        for i in range(np.uint64(lo), np.uint64(hi)):
            on = active[i] or not only_active
            signals[row, i] = derivative[2 * q + 1, i] if on else signals[row, i]
    for i in range(np.uint64(lo), np.uint64(hi)):
        on = active[i] or not only_active
        seat = derivative[1, i] - plant.seat_x * derivative[3, i] + plant.seat_y * derivative[5, i]
        signals[9, i] = seat if on else signals[9, i]
    for c in range(n_corners):
        xc, yc = plant.corner_x[c], plant.corner_y[c]
        r = N_BODY + 3 * c
        s = N_BODY_SIGNALS + N_SIGNALS * c
        for i in range(np.uint64(lo), np.uint64(hi)):
            on = active[i] or not only_active
            zc = state[0, i] - xc * state[2, i] + yc * state[4, i]
            vc = state[1, i] - xc * state[3, i] + yc * state[5, i]
            acc = derivative[1, i] - xc * derivative[3, i] + yc * derivative[5, i]
            zr, vr = road[0, c, i], road[1, c, i]
            signals[s, i] = zc if on else signals[s, i]
            signals[s + 1, i] = vc if on else signals[s + 1, i]
            signals[s + 2, i] = state[r, i] if on else signals[s + 2, i]
            signals[s + 3, i] = state[r + 1, i] if on else signals[s + 3, i]
            signals[s + 4, i] = state[r + 2, i] if on else signals[s + 4, i]
            signals[s + 5, i] = zc - state[r, i] if on else signals[s + 5, i]
            signals[s + 6, i] = vc - state[r + 1, i] if on else signals[s + 6, i]
            signals[s + 7, i] = acc if on else signals[s + 7, i]
            signals[s + 8, i] = streams.corner_out[2, c, i] if on else signals[s + 8, i]
            signals[s + 9, i] = streams.corner_out[0, c, i] if on else signals[s + 9, i]
            signals[s + 10, i] = zr if on else signals[s + 10, i]
            signals[s + 11, i] = vr if on else signals[s + 11, i]
            signals[s + 12, i] = streams.corner_out[1, c, i] if on else signals[s + 12, i]
            signals[s + 13, i] = state[r, i] - zr if on else signals[s + 13, i]
    base = N_BODY_SIGNALS + N_SIGNALS * n_corners
    filters = streams.filter_state
    n_states = filters.shape[0] * filters.shape[1]
    if plant.observe_filters:
        for f in range(filters.shape[0]):
            for q in range(filters.shape[1]):
                for i in range(np.uint64(lo), np.uint64(hi)):
                    signals[base + f * filters.shape[1] + q, i] = filters[f, q, i]
    base += n_states
    points, stride = plant.preview_points, plant.preview_stride
    for t in range(plant.lead_corners.size):
        c = plant.lead_corners[t]
        for j in range(points):
            for i in range(np.uint64(lo), np.uint64(hi)):
                if only_active and not active[i]:
                    continue
                row = 2 * (cars.period[i] * plant.substeps + (j + 1) * stride)
                if plant.streamed:  # (a front wheel: no delay, the ring's own sample)
                    height, velocity = _corner_road(plant, streams.ring, c, i, plant.stream_origin + row)
                else:
                    height, velocity = table[row, 0, c, i], table[row, 1, c, i]
                signals[base + (2 * t) * points + j, i] = height
                signals[base + (2 * t + 1) * points + j, i] = velocity
