"""Roll out any policy on a seeded suite of roads, batched through the native vector env.

A *policy* is anything with Stable-Baselines3's ``predict(observation, state=None,
episode_start=None, deterministic=True) -> (action, state)`` on batched observations: the
controllers of the ``controllers`` package and SB3 models alike. It is built by a factory from
the env, ``make_policy(env) -> policy``, so that it can read the env's public description.

Seeds: every road case and seed index maps to one road-realisation seed, the same for every
policy. Evaluation seeds come from the benchmark range of the seed plan
(:mod:`mr_suspension_env.seeds`), disjoint from the tuning and training seeds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .roads import ISO8608, Bump, Chirp, Road
from .seeds import EVALUATION_SEED_BASE, TRAINING_SEED_LIMIT, evaluation_seed

__all__ = [
    "Policy",
    "RoadCase",
    "ROAD_SUITE",
    "QUICK_SUITE",
    "EVALUATION_SEED_BASE",
    "TRAINING_SEED_LIMIT",
    "evaluation_seed",
    "EvaluationResult",
    "evaluate_policy_on_suite",
    "summarise",
]



class Policy(Protocol):
    def predict(self, observation: NDArray[np.float32], state: Any = None,
                episode_start: NDArray[np.bool_] | None = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]: ...


@dataclass(frozen=True)
class RoadCase:
    """A named road of the benchmark suite. ``random`` cases get a new realisation per seed."""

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


@dataclass
class EvaluationResult:
    """Episode metrics of one policy: ``metrics[key]`` has shape (n_cases, n_seeds)."""

    policy: str
    cases: tuple[str, ...]
    seeds: NDArray[np.int64]                      # (n_cases, n_seeds)
    metrics: dict[str, NDArray[Any]]
    control_dt: float                             # sample interval of the records [s]
    records: dict[str, NDArray[np.float64]] = field(default_factory=dict)  # (steps, n_cases, n_seeds)


RECORD_KEYS = ("body_acc", "deflection", "tire_force", "current", "road_height")


def evaluate_policy_on_suite(make_policy: Callable[[Any], Policy], *, name: str,
                             cases: Sequence[RoadCase] = ROAD_SUITE, n_seeds: int = 5,
                             env_kwargs: Mapping[str, Any] | None = None,
                             case_indices: Sequence[int] | None = None,
                             seeds: NDArray[np.int64] | None = None,
                             record: Iterable[str] = ()) -> EvaluationResult:
    """Run one episode per (case, seed) in a single native vector env and collect the metrics.

    The road seeds are ``evaluation_seed(case_indices[c], k)``, ``case_indices`` being the
    indices of ``cases`` in ROAD_SUITE (by default looked up by name), unless ``seeds`` (an int
    array (n_cases, n_seeds)) gives them, e.g. training seeds for tuning. ``record`` names
    per-step info signals to keep (RECORD_KEYS).
    """
    from .vector_env import MRQuarterCarVectorEnv  # gymnasium only when evaluating

    if n_seeds < 1:
        raise ValueError(f"n_seeds must be >= 1, got {n_seeds}")
    record = tuple(record)
    unknown = sorted(set(record) - set(RECORD_KEYS))
    if unknown:
        raise ValueError(f"cannot record {unknown}; choose from {list(RECORD_KEYS)}")
    names = [case.name for case in cases]
    if seeds is None:
        if case_indices is None:
            suite_names = [case.name for case in ROAD_SUITE]
            case_indices = [suite_names.index(n) if n in suite_names else 500 + i for i, n in enumerate(names)]
        seeds = np.array([[evaluation_seed(c, k) for k in range(n_seeds)] for c in case_indices])
    else:
        seeds = np.asarray(seeds, dtype=np.int64)
        if seeds.shape != (len(cases), n_seeds):
            raise ValueError(f"seeds must have shape {(len(cases), n_seeds)}, got {seeds.shape}")
    roads = [case.road for case in cases for _ in range(n_seeds)]
    env = MRQuarterCarVectorEnv(len(roads), road=roads, **dict(env_kwargs or {}))
    policy = make_policy(env)
    obs, _ = env.reset(seed=[int(s) for s in seeds.ravel()])
    episode_start = np.ones(env.num_envs, dtype=np.bool_)
    kept: dict[str, list[NDArray[np.float64]]] = {key: [] for key in record}
    final: dict[str, Any] | None = None
    for _ in range(env.max_steps):
        action, _ = policy.predict(obs, episode_start=episode_start, deterministic=True)
        obs, _, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32).reshape(env.num_envs, 1))
        episode_start = np.zeros(env.num_envs, dtype=np.bool_)
        for key in record:
            kept[key].append(info[key].copy())
        if (terminated | truncated).all():
            final = info["episode_metrics"]
            break
        if terminated.any():
            raise RuntimeError(f"policy {name!r}: a state became non-finite on "
                               f"{[roads[i] for i in np.flatnonzero(terminated)]}")
    if final is None:
        raise RuntimeError("the episodes did not end together")
    shape = (len(cases), n_seeds)
    metrics = {key: np.asarray(values).reshape(shape) for key, values in final.items()
               if not key.startswith("_")}
    records = {key: np.array(values).reshape(-1, *shape) for key, values in kept.items()}
    env.close()
    return EvaluationResult(name, tuple(names), seeds, metrics, env.control_dt, records)


def summarise(values: NDArray[np.float64], confidence: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of the Student-t confidence interval of the mean over the last axis
    (0 for one sample)."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    n = values.shape[-1]
    mean = float(values.mean(axis=-1)) if values.ndim == 1 else values.mean(axis=-1)
    if n < 2:
        return mean, 0.0 * mean
    sem = values.std(axis=-1, ddof=1) / math.sqrt(n)
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * sem
    return mean, (float(half) if np.ndim(half) == 0 else half)
