"""The tuning objective, in one place: every gain point of every tuned controller, scored.

A point is (controller, gains, seeds): its mean a_w and DLC per tuning road
(``mr_suspension_env.suites.TUNING_ROADS``, road seeds from the seed plan's tuning range),
relative to passive 0 A on the same realisations. ``tune`` scores the registry's grids through
``run_units`` and picks, per controller, the feasible point (DLC ratio <= 1) with the lowest a_w
ratio (ties: the earlier point); the Ray Tune searches (``benchmarks.tuning.search``) score the
same objective seed by seed.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from controllers import registry
from mr_suspension_env.evaluation import evaluate_policy_on_suite
from mr_suspension_env.seeds import tuning_seed
from mr_suspension_env.suites import TUNING_ROADS

from benchmarks.compare.catalogue import BENCHMARK_OBSERVATION
from benchmarks.execution.runner import Execution, run_units

__all__ = ["GRIDS", "REFERENCE", "tuning_seeds", "score", "score_point", "grid_points", "tune"]

#: Gains searched per controller (keyword -> values; the product of the values is searched): the
#: grids of the registry's tuned controllers.
GRIDS: dict[str, dict[str, Sequence[Any]]] = {name: dict(spec.grid) for name, spec in registry.REGISTRY.items()
                                              if spec.grid is not None}
#: The reference every score is relative to.
REFERENCE = "passive-0A"


def tuning_seeds(n_seeds: int) -> np.ndarray:
    """Road seeds (n_roads, n_seeds) of the tuning roads, from the seed plan's tuning range."""
    return np.array([[tuning_seed(c, k) for k in range(n_seeds)] for c in range(len(TUNING_ROADS))])


def score(name: str, gains: dict[str, Any], n_seeds: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean a_w and DLC per training road (over the seeds)."""
    result = evaluate_policy_on_suite(registry.factory(name, **gains), name=name, cases=TUNING_ROADS,
                                      n_seeds=n_seeds, seeds=tuning_seeds(n_seeds),
                                      env_kwargs={"observation": BENCHMARK_OBSERVATION})
    return (result.metrics["body_acc_wk_rms"].astype(float).mean(axis=1),
            result.metrics["dlc"].astype(float).mean(axis=1))


def score_point(point: tuple[str, tuple[tuple[str, Any], ...], int]) -> dict[str, np.ndarray]:
    """One tuning point, ``(controller, gains as (name, value) pairs, seeds)``, as an independent
    unit of ``run_units``: its mean a_w and DLC per training road."""
    name, gains, n_seeds = point
    aw, dlc = score(name, dict(gains), n_seeds)
    return {"a_w": aw, "dlc": dlc}


def grid_points(names: Sequence[str], n_seeds: int) -> list[tuple[str, tuple[tuple[str, Any], ...], int]]:
    """The reference's point, then every grid point of each controller in ``names``."""
    points = [(REFERENCE, (), n_seeds)]
    for name in names:
        grid = GRIDS[name]
        points += [(name, tuple(zip(grid, values)), n_seeds) for values in itertools.product(*grid.values())]
    return points


def tune(names: Sequence[str], n_seeds: int, progress: bool = False,
         execution: Execution = Execution()) -> dict[str, Any]:
    """Every grid point through ``run_units`` on ``execution``; the feasible point with the
    lowest a_w ratio per controller (ties: the earlier point)."""
    points = grid_points(names, n_seeds)
    scores = run_units(score_point, points, execution, progress=progress, desc="tuning points")
    ref_aw, ref_dlc = scores[0]["a_w"], scores[0]["dlc"]
    out: dict[str, Any] = {"reference": {"a_w": ref_aw.tolist(), "dlc": ref_dlc.tolist()}, "controllers": {}}
    for name in names:
        chosen = [(dict(gains), score) for (owner, gains, _), score in zip(points, scores) if owner == name]
        entries = [{"gains": gains, "a_w_ratio": float(np.mean(score["a_w"] / ref_aw)),
                    "dlc_ratio": float(np.mean(score["dlc"] / ref_dlc))} for gains, score in chosen]
        feasible = [p for p in entries if p["dlc_ratio"] <= 1.0]
        best = min(feasible, key=lambda p: p["a_w_ratio"]) if feasible else None
        out["controllers"][name] = {"grid": {k: list(v) for k, v in GRIDS[name].items()}, "points": entries,
                                    "best": best}
        print(f"{name}: best {best}")
    return out


