"""The road suites of the project, in one place: the benchmark's, the tuner's and the trainers'.

A :class:`RoadCase` names a road (a random ISO 8608 road gets a new realisation per seed; a
deterministic profile drives every seed alike). Which seeds each suite drives is the seed plan's
business (:mod:`mr_suspension_env.seeds`): the benchmark's evaluation seeds, the tuner's tuning
seeds and the trainers' training seeds are disjoint, so no road a law was tuned or an agent
trained on is scored.

* ``ROAD_SUITE``: the benchmark (``mr-compare-policies``), ISO 8608 classes A-E at 36, 72 and
  108 km/h, two bumps, a pothole and a chirp; ``QUICK_SUITE`` two of them for smoke runs;
* ``HELD_OUT_SUITE``: the suite's ISO B-D cases, on which the agents' targets are scored;
  ``HELD_OUT_CLASS_C`` its class-C cases, the trainer's final check;
* ``TUNING_ROADS``: ISO B-D at 10, 20 and 30 m/s, the tuner's roads;
* :func:`training_roads`: ISO B-D at 10-30 m/s spread over a trainer's cars.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .roads import ISO8608, Bump, Chirp, Road

__all__ = ["RoadCase", "ROAD_SUITE", "ROAD_CASES", "QUICK_SUITE", "HELD_OUT_SUITE", "HELD_OUT_CLASS_C",
           "TUNING_ROADS", "TRAINING_CLASSES", "TRAINING_SPEED_RANGE", "check_speed_range", "training_roads",
           "suite_index"]


@dataclass(frozen=True)
class RoadCase:
    """A named road of a suite. ``random`` cases get a new realisation per seed."""

    name: str
    road: Road
    description: str

    @property
    def random(self) -> bool:
        return self.road.is_random


def _iso_cases() -> list[RoadCase]:
    cases = []
    for road_class in "ABCDE":
        for kmh in (36, 72, 108):
            cases.append(RoadCase(f"iso-{road_class}-{kmh}", ISO8608(road_class, speed=kmh / 3.6),
                                  f"ISO 8608 class {road_class} at {kmh} km/h"))
    return cases


#: The benchmark suite: ISO 8608 classes A-E at 36, 72 and 108 km/h; a 50 mm and a 100 mm bump
#: (1 - cos, 0.5 m long, 36 km/h); a 50 mm pothole (0.3 m, 36 km/h); a 10 mm chirp 0.5-20 Hz.
ROAD_SUITE: tuple[RoadCase, ...] = (
    *_iso_cases(),
    RoadCase("bump-50mm", Bump(height=0.05, length=0.5, speed=10.0, start_distance=10.0),
             "50 mm (1 - cos) bump, 0.5 m long, at 36 km/h"),
    RoadCase("bump-100mm", Bump(height=0.10, length=0.5, speed=10.0, start_distance=10.0),
             "100 mm (1 - cos) bump, 0.5 m long, at 36 km/h"),
    RoadCase("pothole-50mm", Bump(height=-0.05, length=0.3, speed=10.0, start_distance=10.0),
             "50 mm deep (1 - cos) pothole, 0.3 m long, at 36 km/h"),
    RoadCase("chirp", Chirp(amplitude=0.01, f_start=0.5, f_end=20.0, sweep_time=10.0),
             "10 mm logarithmic chirp, 0.5 to 20 Hz over 10 s"),
)
ROAD_CASES: dict[str, RoadCase] = {case.name: case for case in ROAD_SUITE}
#: A small suite for smoke runs.
QUICK_SUITE: tuple[RoadCase, ...] = tuple(ROAD_CASES[name] for name in ("iso-C-72", "bump-50mm"))
#: The benchmark's held-out cases of the agents' targets: ISO 8608 classes B-D at 36-108 km/h.
HELD_OUT_SUITE: tuple[str, ...] = tuple(f"iso-{c}-{v}" for c in "BCD" for v in (36, 72, 108))
#: The trainer's final check: the suite's ISO 8608 class C cases.
HELD_OUT_CLASS_C: tuple[str, ...] = ("iso-C-36", "iso-C-72", "iso-C-108")

#: The tuner's roads: ISO 8608 classes B, C and D at 10, 20 and 30 m/s.
TUNING_ROADS: tuple[RoadCase, ...] = tuple(
    RoadCase(f"train-iso-{c}-{int(v)}", ISO8608(c, speed=v), f"ISO 8608 class {c} at {v:g} m/s")
    for c in "BCD" for v in (10.0, 20.0, 30.0))

#: ISO 8608 classes of the training roads.
TRAINING_CLASSES: tuple[str, ...] = ("B", "C", "D")
#: Range of training speeds [m/s] (36 to 108 km/h).
TRAINING_SPEED_RANGE: tuple[float, float] = (10.0, 30.0)


def suite_index(name: str) -> int:
    """The index of benchmark case ``name`` in ROAD_SUITE (its seeds' case index); KeyError
    listing the names if unknown."""
    for index, case in enumerate(ROAD_SUITE):
        if case.name == name:
            return index
    raise KeyError(f"unknown road {name!r}; choose from {list(ROAD_CASES)}")


def check_speed_range(speeds: Sequence[float]) -> tuple[float, float]:
    """``speeds`` as (lo, hi) [m/s] with 0 < lo <= hi finite, else ValueError."""
    if len(speeds) != 2:
        raise ValueError(f"speeds must be (lo, hi) [m/s], got {speeds!r}")
    lo, hi = (float(s) for s in speeds)
    if not (0.0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"speeds must be (lo, hi) with 0 < lo <= hi [m/s], got {speeds!r}")
    return lo, hi


def training_roads(num_envs: int, classes: Sequence[str] = TRAINING_CLASSES,
                   speeds: tuple[float, float] = TRAINING_SPEED_RANGE) -> list[ISO8608]:
    """One ISO 8608 road per car, covering ``classes`` x ``speeds``.

    Car i drives class ``classes[i % len(classes)]`` at speed
    ``lo + (hi - lo) * (i // len(classes)) / (ceil(num_envs / len(classes)) - 1)`` [m/s]
    (``lo`` for a single speed slot): each group of ``len(classes)`` consecutive cars shares a
    speed, and the speeds are evenly spread from lo to hi.
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
    if not classes:
        raise ValueError("classes must name at least one ISO 8608 class")
    lo, hi = check_speed_range(speeds)
    slots = math.ceil(num_envs / len(classes))
    roads = []
    for i in range(int(num_envs)):
        slot = i // len(classes)
        speed = lo if slots == 1 else lo + (hi - lo) * slot / (slots - 1)
        roads.append(ISO8608(classes[i % len(classes)], speed=speed))
    return roads
