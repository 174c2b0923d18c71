"""The vehicle task (validated once) and the batched simulation the vehicle envs are shells on.

``VehicleTask`` mirrors ``SuspensionTask`` for a vehicle of several corners: the same options
where they apply (the quarter car's signal names per corner, preview, sensor noise, the force
action, current lag through the damper's time constant, duration, reward weights), with the
vehicle's own (``vehicle``, ``speed``, ``track_coherence``). ``VehicleSimulation`` holds n
vehicles and advances them with ``vehicles.kernel``.

Roads: one road in space. Corner c, d_c behind the front axle, meets at time t what the front
axle met at t - d_c / V. One ISO 8608 road by shaping filter is streamed (``vehicles.streams``:
O(1) memory, the rear wheels read the front's samples from a ring). Other roads are tabulated
per episode: every corner's column is its track's realisation sampled at t - d_c / V on the
half-step grid (exact for harmonic ISO 8608 roads, whose full-car tracks are those of
:class:`TwoTrackISO8608`, and the deterministic profiles, which hit both tracks or, given as a
(left, right) pair, one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..damper import Damper, PolynomialMRDamper
from ..dynamics import N_COSTS, SIGNAL_NAMES
from ..kernel import N_WK_SECTIONS, compiled_entry, observe
from ..memory import check_fits
from ..metrics import ROTATION_FACTORS, comfort_reaction, we_bilinear_sos
from ..roads import ISO8608, Road, RoadRealisation, make_road
from ..simulation import (ACTIONS, DEFAULT_MAX_FORCE, DEFAULT_PREVIEW_POINTS, DEFAULT_PREVIEW_TIME,
                          SuspensionTask, noise_key, observation_noise_stds)
from ..two_track import TwoTrackISO8608
from ..validation import check_nonnegative, check_positive
from .kernel import (BODY_SIGNALS, CORNER_TOTALS, N_BODY, N_FILTERS, VEHICLE_TOTALS, VehicleCars,
                     VehiclePlant, VehicleStreams, _corner_road, advance_vehicles, generate_streams,
                     store_signals, write_tracks)
from .streams import hermite_weights, stream_constants
from .params import VehicleParams, vehicle_preset

__all__ = ["VehicleTask", "VehicleSimulation", "vehicle_signal_names", "TRACK_COHERENCE",
           "vehicle_default_observation"]

#: How the full car's two wheel tracks of one ISO 8608 road relate.
TRACK_COHERENCE: tuple[str, ...] = ("isotropic", "ammon", "identical")
FILTER_GROUP = "comfort_state"  # Wk (seat), We (pitch), We (roll) filter states, 24 entries
PREVIEW_GROUPS = ("road_preview", "road_velocity_preview")
_QUARTER_DEFAULT = ("deflection", "deflection_rate", "body_vel", "body_acc", "wheel_vel", "current")


def _suffixed(name: str, suffix: str) -> str:
    return f"{name}_{suffix}" if suffix else name


def vehicle_signal_names(vehicle: VehicleParams) -> tuple[str, ...]:
    """Signal rows of a vehicle: BODY_SIGNALS, then each corner's quarter-car signals
    (``deflection_fl``, ...; unsuffixed for the quarter car)."""
    return BODY_SIGNALS + tuple(_suffixed(name, suffix) for suffix in vehicle.corner_names
                                for name in SIGNAL_NAMES)


def vehicle_default_observation(vehicle: VehicleParams) -> tuple[str, ...]:
    """The quarter car's default signals at every corner, and the body's rotation rates."""
    body = tuple(f"{dof}_rate" for dof in vehicle.dofs if dof != "heave")
    return _QUARTER_DEFAULT + body


@dataclass(frozen=True)
class VehicleTask:
    """Everything that defines a vehicle episode, validated.

    Attributes
    ----------
    vehicle : VehicleParams or str
        The vehicle, or a preset name (``vehicles.params.VEHICLE_PRESETS``).
    damper : Damper
        The damper model of every strut (the paper's polynomial MR damper by default).
    road : Road, str, or (left, right)
        One road for every track, or a pair for the full car's left and right tracks (None: flat).
    speed : float or None
        Forward speed [m/s] for the rear axle's delay; default: the road's ``speed``.
    track_coherence : "isotropic", "ammon" or "identical"
        For a full car on one ISO 8608 road: its two tracks with the isotropic coherence of
        ``two_track`` (default), Ammon's fit (classes A-E), or the same profile on both.
    sim_dt, control_dt, duration, reward_weights, preview_time, preview_points,
    observation_noise, action, max_force, force_tolerance
        As ``SuspensionTask`` (the force action is one force per corner [N]).
    observation : sequence of str
        Signal names (``vehicle_signal_names``), a quarter-car signal name for that signal at
        every corner, or a group: ``comfort_state`` (the Wk and We filter states), ``road_preview``
        / ``road_velocity_preview`` (ahead of each track's front wheel).
    """

    vehicle: VehicleParams | str = "full"
    damper: Damper = field(default_factory=PolynomialMRDamper)
    road: Any = "iso-C"
    speed: float | None = None
    track_coherence: str = "isotropic"
    sim_dt: float = 0.001
    control_dt: float = 0.005
    duration: float = 10.0
    observation: Sequence[str] | None = None
    reward_weights: Mapping[str, float] | None = None
    preview_time: float | None = None
    preview_points: int | None = None
    observation_noise: Mapping[str, float] | Sequence[float] | None = None
    action: str = "current"
    max_force: float | None = None
    force_tolerance: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        vehicle = vehicle_preset(self.vehicle) if isinstance(self.vehicle, str) else self.vehicle
        if not isinstance(vehicle, VehicleParams):
            raise TypeError(f"vehicle must be a VehicleParams or a preset name, got {self.vehicle!r}")
        set_(self, "vehicle", vehicle)
        if not isinstance(self.damper, Damper):
            raise TypeError(f"damper must be a Damper, got {type(self.damper).__name__}")
        # the quarter car's own checks (time steps, duration, weights, stability) per corner
        checked: dict = {}
        for c in vehicle.corners:
            if c.params not in checked:
                checked[c.params] = SuspensionTask(
                    params=c.params, damper=self.damper, road=ISO8608("C", speed=20.0), sim_dt=self.sim_dt,
                    control_dt=self.control_dt, duration=self.duration, reward_weights=self.reward_weights)
        corner_tasks = [checked[c.params] for c in vehicle.corners]
        first = corner_tasks[0]
        for name in ("sim_dt", "control_dt", "duration", "n_sub", "n_steps", "reward_weights",
                     "weights", "wk_sections"):
            set_(self, name, getattr(first, name))
        set_(self, "models", tuple(t.model for t in corner_tasks))
        set_(self, "roads", self._check_roads())
        set_(self, "speed", self._check_speed())
        if self.track_coherence not in TRACK_COHERENCE:
            raise ValueError(f"track_coherence must be one of {TRACK_COHERENCE}, got {self.track_coherence!r}")
        if self.track_coherence == "ammon":
            for road in self.roads:
                if isinstance(road, ISO8608):
                    TwoTrackISO8608(road, 1.0, "ammon")  # (refuses classes without a preset)
        self._set_observation()
        self._set_streams()
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
        force = self.action == "force"
        for name, value, default in (("max_force", self.max_force, DEFAULT_MAX_FORCE),
                                     ("force_tolerance", self.force_tolerance, 0.0)):
            if value is not None and not force:
                raise ValueError(f"{name} applies only with action='force' (the action is {self.action!r})")
            checked = (check_positive if name == "max_force" else check_nonnegative)(
                name, default if value is None else value)
            set_(self, name, checked if force else None)

    # ------------------------------------------------------------------ roads

    def _check_roads(self) -> tuple[Road | None, ...]:
        """One road per track (left, right for a full car; one otherwise)."""
        n_tracks = 2 if len(self.vehicle.corners) == 4 else 1
        road = self.road
        if isinstance(road, (tuple, list)):
            if n_tracks == 1 or len(road) != 2:
                raise ValueError(f"a (left, right) pair of roads is for the full car; this vehicle has "
                                 f"{n_tracks} track(s): pass one road")
            return tuple(None if r is None else make_road(r) for r in road)
        if not isinstance(road, (Road, str)):
            raise TypeError(f"road must be a Road, a road name or a (left, right) pair, got {road!r}")
        return (make_road(road),) * n_tracks

    def _check_speed(self) -> float:
        speeds = {float(r.speed) for r in self.roads if r is not None and hasattr(r, "speed")}
        if self.speed is not None:
            speed = check_positive("speed", self.speed)
            if speeds and speeds != {speed}:
                raise ValueError(f"speed={speed} m/s differs from the road's {sorted(speeds)} m/s: leave it None")
            return speed
        if len(speeds) > 1:
            raise ValueError(f"the tracks' roads have different speeds {sorted(speeds)} m/s: one car has one speed")
        if not speeds:
            if self.vehicle.wheelbase == 0.0:
                return 1.0  # a quarter car needs no speed
            raise ValueError("the road has no speed (a profile in time): pass speed=... [m/s] for the rear "
                             "axle's delay")
        return speeds.pop()

    def _set_streams(self) -> None:
        """Streamed roads (one ISO 8608 road by shaping filter on every track): the filter, each
        corner's track and its delay in half-steps (whole part and Hermite weights), the ring."""
        set_ = object.__setattr__
        road = self.roads[0]
        streamed = (isinstance(road, ISO8608) and road.method == "filter"
                    and all(r is road for r in self.roads))
        set_(self, "streamed", streamed)
        if not streamed:
            return
        two = len(self.roads) == 2 and self.track_coherence != "identical"
        width = 2.0 * max(c.y for c in self.vehicle.corners) if two else 1.0
        set_(self, "stream", stream_constants(road, 0.5 * self.sim_dt, 2 if two else 1, width,
                                              self.track_coherence if two else "isotropic"))
        set_(self, "corner_track", tuple(self.vehicle.tracks) if two else (0,) * self.n_corners)
        shifts, weights = [], []
        for delay in self.axle_delays:
            steps = delay / (0.5 * self.sim_dt)
            whole = int(np.floor(steps + 1e-9))
            fraction = max(steps - whole, 0.0) if abs(steps - round(steps)) > 1e-9 else 0.0
            shifts.append(whole)
            weights.append(hermite_weights(1.0 - fraction))
        set_(self, "corner_shift", tuple(shifts))
        set_(self, "corner_hermite", np.array(weights))
        set_(self, "stream_origin", max(shifts) + 1)
        needed = 2 * self.n_sub + 2 * self.preview_reach + max(shifts) + 3
        set_(self, "ring_rows", 1 << (needed - 1).bit_length())  # a power of two: rows by bitmask

    @property
    def axle_delays(self) -> tuple[float, ...]:
        """Each corner's delay behind the front axle [s]: d_c / V."""
        return tuple(lag / self.speed for lag in self.vehicle.axle_lag)

    @property
    def table_rows(self) -> int:
        """Half-step rows of a road table: the episode and, with a preview, its reach beyond."""
        return 2 * (self.n_steps * self.n_sub + self.preview_reach) + 1

    def realise_tracks(self, rng: np.random.Generator) -> tuple[RoadRealisation | None, ...]:
        """A realisation of each track's tabulated road from ``rng`` (the left track first)."""
        horizon = self.duration + self.preview_reach * self.sim_dt + max(self.axle_delays)
        left, *rest = self.roads
        if len(self.roads) == 2 and self.roads[0] is self.roads[1] and isinstance(left, ISO8608):
            if self.track_coherence != "identical":
                width = 2.0 * max(c.y for c in self.vehicle.corners)
                return TwoTrackISO8608(left, width, self.track_coherence).realise(rng, horizon)
            one = replace(left, method="harmonic").realise(rng, horizon)
            return one, one
        out = []
        for road in self.roads:
            if road is None:
                out.append(None)
            elif isinstance(road, ISO8608):
                out.append(replace(road, method="harmonic").realise(rng, horizon))
            else:
                out.append(road.realise(rng if road.is_random else None, horizon))
        return tuple(out)

    # ------------------------------------------------------------------ observation

    def _set_observation(self) -> None:
        set_ = object.__setattr__
        vehicle = self.vehicle
        signals = vehicle_signal_names(vehicle)
        index = {name: k for k, name in enumerate(signals)}
        set_(self, "signal_names", signals)
        observation = vehicle_default_observation(vehicle) if self.observation is None else self.observation
        if isinstance(observation, str) or not isinstance(observation, Sequence) or not observation:
            raise ValueError(f"observation must be a non-empty sequence of names, got {observation!r}")
        observation = tuple(observation)
        if len(set(observation)) != len(observation):
            raise ValueError(f"observation names repeat: {list(observation)}")
        preview = [name for name in observation if name in PREVIEW_GROUPS]
        if (self.preview_time is not None or self.preview_points is not None) and not preview:
            raise ValueError("preview_time and preview_points apply only with a preview group "
                             f"({PREVIEW_GROUPS}) in the observation")
        points, stride = 0, 0
        if preview:
            time = check_positive("preview_time", DEFAULT_PREVIEW_TIME if self.preview_time is None else self.preview_time)
            points = DEFAULT_PREVIEW_POINTS if self.preview_points is None else self.preview_points
            if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 1:
                raise ValueError(f"preview_points must be a positive int, got {points!r}")
            stride_f = time / points / self.sim_dt
            stride = int(round(stride_f))
            if stride < 1 or abs(stride_f - stride) > 1e-9 * max(1.0, stride_f):
                raise ValueError(f"preview_time / preview_points ({time!r} / {points}) must be a whole multiple "
                                 f"of sim_dt ({self.sim_dt!r} s)")
        set_(self, "preview_count", int(points))
        set_(self, "preview_stride", stride)
        lead = tuple(c for c, lag in enumerate(vehicle.axle_lag) if lag == 0.0)
        set_(self, "lead_corners", lead)
        filter_row = len(signals)
        preview_row = filter_row + N_FILTERS * 2 * N_WK_SECTIONS
        names: list[str] = []
        rows: list[int] = []
        sizes: list[int] = []
        for name in observation:
            if not isinstance(name, str):
                raise TypeError(f"observation names must be str, got {name!r}")
            start = len(names)
            if name in index:
                names.append(name)
                rows.append(index[name])
            elif name in SIGNAL_NAMES:  # that signal at every corner
                for suffix in vehicle.corner_names:
                    names.append(_suffixed(name, suffix))
                    rows.append(index[_suffixed(name, suffix)])
            elif name == FILTER_GROUP:
                for q in range(N_FILTERS * 2 * N_WK_SECTIONS):
                    names.append(f"{FILTER_GROUP}_{q}")
                    rows.append(filter_row + q)
            elif name in PREVIEW_GROUPS:
                kind = PREVIEW_GROUPS.index(name)
                for t, c in enumerate(lead):
                    suffix = vehicle.corner_names[c]
                    for j in range(points):
                        names.append(_suffixed(f"{name}", suffix) + f"_{j + 1}")
                        rows.append(preview_row + (2 * t + kind) * points + j)
            else:
                raise ValueError(f"unknown observation name {name!r}; known: the signals {list(signals)}, "
                                 f"the quarter-car names {list(SIGNAL_NAMES)} (at every corner), and the groups "
                                 f"{[FILTER_GROUP, *PREVIEW_GROUPS]}")
            sizes.append(len(names) - start)
        set_(self, "observation", observation)
        set_(self, "observation_names", tuple(names))
        index_array = np.array(rows, dtype=np.intp)
        index_array.setflags(write=False)
        set_(self, "observation_index", index_array)
        set_(self, "signal_rows", preview_row + 2 * len(lead) * points)
        set_(self, "observe_filters", FILTER_GROUP in observation)
        set_(self, "observation_noise", observation_noise_stds(self.observation_noise, observation, sizes))

    @property
    def preview_reach(self) -> int:
        """RK4 steps from now to the farthest preview point (0 without preview)."""
        return self.preview_stride * self.preview_count

    @property
    def n_corners(self) -> int:
        return len(self.vehicle.corners)

    @property
    def max_current(self) -> float:
        return self.damper.max_current

    def plant(self, max_periods: int | None = None) -> VehiclePlant:
        """The kernel's constants for episodes of ``max_periods`` (default: the duration)."""
        vehicle = self.vehicle
        sections = np.stack([self.wk_sections, we_bilinear_sos(self.sim_dt, band_limit=self.sim_dt < 1.0 / 200.0),
                             we_bilinear_sos(self.sim_dt, band_limit=self.sim_dt < 1.0 / 200.0)])
        factors = np.array([1.0, ROTATION_FACTORS["pitch"] if "pitch" in vehicle.dofs else 0.0,
                            ROTATION_FACTORS["roll"] if "roll" in vehicle.dofs else 0.0])
        constants = [np.array([c.x for c in vehicle.corners]), np.array([c.y for c in vehicle.corners]),
                     self.models[0].table, np.array([c.params.static_load for c in vehicle.corners]),
                     np.array([c.params.stroke for c in vehicle.corners]), np.asarray(self.weights, dtype=np.float64),
                     sections, factors, np.array(self.lead_corners, dtype=np.intp),
                     np.array(self.observation_noise, dtype=np.float64)]
        for array in constants:
            array.setflags(write=False)
        x, y, table, load, stroke, weights, sections, factors, lead, noise = constants
        physics = np.array([list(m.physics) for m in self.models], dtype=np.float64)
        physics.setflags(write=False)
        return VehiclePlant(
            corner_physics=physics, corner_x=x, corner_y=y,
            inv_mass=1.0 / vehicle.sprung_mass,
            inv_pitch=1.0 / vehicle.pitch_inertia if vehicle.pitch_inertia else 0.0,
            inv_roll=1.0 / vehicle.roll_inertia if vehicle.roll_inertia else 0.0,
            seat_x=vehicle.seat[0], seat_y=vehicle.seat[1], damper_table=table, static_load=load,
            stroke=stroke, max_current=self.max_current, weights=weights, sections=sections,
            comfort_factors=factors, sim_dt=self.sim_dt, substeps=self.n_sub,
            max_periods=self.n_steps if max_periods is None else min(self.n_steps, int(max_periods)),
            observe_filters=self.observe_filters, lead_corners=lead,
            preview_stride=self.preview_stride, preview_points=self.preview_count,
            observation_noise=noise, noisy=bool(np.any(noise > 0.0)), **self._stream_plant())

    def _stream_plant(self) -> dict[str, Any]:
        """The plant's stream fields (placeholders of the same types with tabulated roads)."""
        c = self.n_corners
        if not self.streamed:
            empty = {"stream_phi": np.zeros((3, 3)), "stream_noise": np.zeros((3, 3)),
                     "stream_outputs": np.zeros((1, 2, 3)), "stream_mix": np.zeros((1, 1)),
                     "corner_track": np.zeros(c, dtype=np.intp), "corner_shift": np.zeros(c, dtype=np.int64),
                     "corner_hermite": np.zeros((c, 8))}
            fields: dict[str, Any] = empty
        else:
            k = self.stream
            fields = {"stream_phi": k.phi.copy(), "stream_noise": k.noise.copy(), "stream_outputs": k.outputs.copy(),
                      "stream_mix": k.mix.copy(), "corner_track": np.array(self.corner_track, dtype=np.intp),
                      "corner_shift": np.array(self.corner_shift, dtype=np.int64),
                      "corner_hermite": self.corner_hermite.copy()}
        for array in fields.values():
            array.setflags(write=False)
        return {**fields, "streamed": self.streamed, "stream_origin": self.stream_origin if self.streamed else 0,
                "half_step": 0.5 * self.sim_dt}

    def memory_estimate(self, n: int) -> int:
        """Bytes of n vehicles' arrays (the road tables dominate)."""
        rows = N_BODY + 3 * self.n_corners
        roads = (self.ring_rows * 2 * len(self.stream.mix) + 2 * 3 * len(self.stream.mix) if self.streamed
                 else self.table_rows * 2 * self.n_corners)
        per_car = 8 * (roads + 6 * rows + self.signal_rows
                       + len(VEHICLE_TOTALS) + len(CORNER_TOTALS) * self.n_corners + 64)
        return n * (per_car + 4 * len(self.observation_names))


class VehicleSimulation:
    """Run-time arrays of n vehicles on one task, advanced one control period at a time.

    Read ``plant``, ``cars`` and ``streams``; write only ``cars.command`` ((corners, n) currents
    [A] held over the next period). Each reset tabulates the car's roads for its episode."""

    def __init__(self, task: VehicleTask, n: int, max_periods: int | None = None) -> None:
        if not isinstance(task, VehicleTask):
            raise TypeError(f"task must be a VehicleTask, got {type(task).__name__}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"the number of vehicles must be a positive int, got {n!r}")
        n = int(n)
        check_fits(f"{n:,} vehicles of this task", task.memory_estimate(n),
                   "lower num_envs, the duration or preview_time")
        self.task, self.n = task, n
        self.plant = task.plant(max_periods)
        c = task.n_corners
        rows = N_BODY + 3 * c
        self.cars = VehicleCars(
            state=np.zeros((rows, n)), command=np.zeros((c, n)), active=np.ones(n, dtype=np.bool_),
            period=np.zeros(n, dtype=np.int64), signals=np.zeros((task.signal_rows, n)),
            returns=np.zeros((1 + N_COSTS, n)), flags=np.zeros((2, n), dtype=np.bool_),
            observation=np.zeros((n, len(task.observation_names)), dtype=np.float32),
            observation_index=task.observation_index)
        self.streams = VehicleStreams(
            road_table=np.zeros((1, 2, c, n) if task.streamed else (task.table_rows, 2, c, n)),
            road_window=np.zeros((2 * task.n_sub + 1, 2, c, n)), stages=np.zeros((5, rows, n)),
            corner_out=np.zeros((4, c, n)), scratch=np.zeros((4, n)), filter_state=np.zeros((N_FILTERS, 2 * N_WK_SECTIONS, n)),
            totals=np.zeros((len(VEHICLE_TOTALS) + len(CORNER_TOTALS) * c, n)),
            noise_key=np.zeros(n, dtype=np.uint64),
            stream_state=np.zeros((len(task.stream.mix[0]) if task.streamed else 1, 3, n)),
            stream_key=np.zeros((len(task.stream.mix[0]) if task.streamed else 1, n), dtype=np.uint64),
            stream_index=np.zeros(n, dtype=np.int64),
            ring=np.zeros((task.ring_rows, 2, len(task.stream.mix), n) if task.streamed else (1, 2, 1, n)))
        self._half_step = 0.5 * task.sim_dt
        self._noise_sources: dict[int, tuple[np.random.Generator, int]] = {}
        self._over = np.zeros(n, dtype=np.bool_)
        self._n_over = 0
        self._all_active = True
        self._entry: Any = None  # the compiled kernel for these bundles' types
        self._everyone = np.ones(n, dtype=np.bool_)

    def reset_cars(self, cars: NDArray[np.intp], rngs: Sequence[np.random.Generator]) -> None:
        """Start ``cars`` at rest on fresh realisations of their roads, drawn from ``rngs``."""
        task, table = self.task, self.streams.road_table
        cars = np.asarray(cars, dtype=np.intp)
        delays = task.axle_delays
        tracks = task.vehicle.tracks
        for car, rng in zip(cars.tolist(), rngs, strict=True):
            if task.streamed:
                self._start_streams(car, rng)
                self.streams.noise_key[car] = noise_key(self._noise_sources, car, rng) if self.plant.noisy else 0
                continue
            realisations = task.realise_tracks(rng)
            for c in range(task.n_corners):
                track = realisations[tracks[c]]
                if track is None:
                    table[:, :, c, car] = 0.0
                else:
                    table[:, 0, c, car], table[:, 1, c, car] = track.sample(-delays[c], self._half_step,
                                                                            task.table_rows)
            self.streams.noise_key[car] = noise_key(self._noise_sources, car, rng) if self.plant.noisy else 0
        if task.streamed:
            heights = np.array([[_corner_road(self.plant, self.streams.ring, c, car, task.stream_origin)[0]
                                 for car in cars.tolist()] for c in range(task.n_corners)])
        else:
            heights = table[0, 0][:, cars]
        self.cars.state[:, cars] = self._rest_on(heights)
        self.cars.command[:, cars] = 0.0
        self.cars.period[cars] = 0
        self.cars.returns[:, cars] = 0.0
        self.cars.flags[:, cars] = False
        self.streams.filter_state[:, :, cars] = 0.0
        self.streams.totals[:, cars] = 0.0
        self._over[cars] = False
        self._n_over = int(np.count_nonzero(self._over))
        store_signals(self.plant, self.cars, self.streams, 0, self.n)

    def _start_streams(self, car: int, rng: np.random.Generator) -> None:
        """Car ``car``'s streams from ``rng`` (per stream: its key, then its stationary start
        from three normal deviates), generated ahead over the first period and the preview."""
        task, streams = self.task, self.streams
        for st in range(streams.stream_state.shape[0]):
            streams.stream_key[st, car] = np.uint64(int(rng.integers(0, np.iinfo(np.uint64).max, dtype=np.uint64,
                                                                     endpoint=True)))
            streams.stream_state[st, :, car] = task.stream.start @ rng.standard_normal(3)
        streams.stream_index[car] = 0
        write_tracks(self.plant, streams, car, 0)
        generate_streams(self.plant, streams, car, task.stream_origin + 2 * task.n_sub + 2 * task.preview_reach)

    def _rest_on(self, heights: NDArray[np.float64]) -> NDArray[np.float64]:
        """States at rest on the corners' road heights ((corners, m) [m]): the static balance of
        the springs (the body's least-squares fit of the heights weighted by the series
        stiffnesses, each wheel between its strut and tyre): exactly on the road where the
        heights lie in one plane. Computed car by car, so a car's state does not depend on how
        many are reset with it."""
        vehicle = self.task.vehicle
        dofs = len(vehicle.dofs)
        jac = vehicle.kinematics
        k_s = np.array([c.params.spring_stiffness for c in vehicle.corners])
        k_t = np.array([c.params.tire_stiffness for c in vehicle.corners])
        series = k_s * k_t / (k_s + k_t)
        fit = np.linalg.solve(jac.T @ (series[:, None] * jac), jac.T * series)  # (dofs, corners)
        state = np.zeros((N_BODY + 3 * len(vehicle.corners), heights.shape[1]))
        for k in range(heights.shape[1]):
            body = fit @ heights[:, k]
            corner = jac @ body
            state[0:2 * dofs:2, k] = body
            state[N_BODY::3, k] = (k_s * corner + k_t * heights[:, k]) / (k_s + k_t)
        return state

    def observation(self) -> NDArray[np.float32]:
        """(n, k) float32 observations now (a new array)."""
        observe(self.plant, self.cars, self.streams.noise_key, self._everyone, 0, self.n)
        return self.cars.observation.copy()

    def advance(self, active: NDArray[np.bool_] | None = None) -> tuple[NDArray[np.float32], int]:
        """One control period for every vehicle (or those ``active``) with ``cars.command``
        held; returns the new observations and how many episodes ended."""
        c = self.cars
        if active is None:
            if not self._all_active:
                c.active[:] = True
                self._all_active = True
        else:
            c.active[:] = active
            self._all_active = False
        if self._n_over and (self._over & c.active).any():
            raise RuntimeError("a vehicle's episode is over: reset it before advancing")
        if self._entry is None:
            self._entry = compiled_entry(advance_vehicles, self.plant, c, self.streams, 0, 0)
        ended = self._entry(self.plant, c, self.streams, 0, self.n)
        if ended:
            self._over |= c.flags[0] | c.flags[1]
            self._n_over = int(np.count_nonzero(self._over))
        return c.observation.copy(), ended

    def episode_metrics(self, cars: NDArray[np.intp]) -> dict[str, Any]:
        """Episode metrics of ``cars`` so far (arrays of len(cars)): a_v and its parts, VDV, per
        corner DLC, deflection and stroke use (keys suffixed by corner), and over the corners
        the worst DLC (``dlc_max``) and RMS deflection (``deflection_rms_max``) and the mean
        current (``current_mean``)."""
        task = self.task
        totals = self.streams.totals[:, cars]
        count = np.maximum(self.cars.period[cars] * task.n_sub, 1).astype(np.float64)
        dt = task.sim_dt
        t = {name: totals[k] for k, name in enumerate(VEHICLE_TOTALS)}
        with np.errstate(invalid="ignore", over="ignore"):
            out: dict[str, Any] = {
                "a_v": np.sqrt(t["a_v_sq"] / count),
                "seat_acc_wk_rms": np.sqrt(t["acc_w_sq"] / count),
                "pitch_acc_we_rms": np.sqrt(t["pitch_w_sq"] / count),
                "roll_acc_we_rms": np.sqrt(t["roll_w_sq"] / count),
                "seat_acc_rms": np.sqrt(t["acc_sq"] / count),
                "seat_acc_peak": t["acc_peak"].copy(),
                "vdv": ((t["vdv_z"] + t["vdv_pitch"] + t["vdv_roll"]) * dt) ** 0.25,
                "duration": count * dt,
            }
            base = len(VEHICLE_TOTALS)
            for c, (corner, suffix) in enumerate(zip(task.vehicle.corners, task.vehicle.corner_names)):
                row = {name: totals[base + len(CORNER_TOTALS) * c + k] for k, name in enumerate(CORNER_TOTALS)}
                mean = row["tire"] / count
                variance = np.maximum(row["tire_sq"] / count - mean * mean, 0.0)
                for key, value in (("dlc", np.sqrt(variance) / corner.params.static_load),
                                   ("deflection_rms", np.sqrt(row["deflection_sq"] / count)),
                                   ("deflection_max", row["deflection_peak"].copy()),
                                   ("stroke_hits", row["stroke_hits"].copy()),
                                   ("lift_off_fraction", row["lift_off"] / count),
                                   ("current_mean", row["current_abs"] / count)):
                    out[_suffixed(key, suffix)] = value
        suffixes = task.vehicle.corner_names
        if len(suffixes) > 1:  # the vehicle's worst corner, and the mean current
            out["dlc_max"] = np.max([out[f"dlc_{s}"] for s in suffixes], axis=0)
            out["deflection_rms_max"] = np.max([out[f"deflection_rms_{s}"] for s in suffixes], axis=0)
            out["current_mean"] = np.mean([out[f"current_mean_{s}"] for s in suffixes], axis=0)
        out["comfort_class"] = [comfort_reaction(float(a)) if np.isfinite(a) else "" for a in out["a_v"]]
        return out

    @property
    def time(self) -> NDArray[np.float64]:
        """Simulated time of each vehicle in its episode [s]."""
        return self.cars.period * self.task.control_dt

