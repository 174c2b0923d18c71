"""Ray Tune searches over the controller-tuning objective of ``benchmarks.tuning.points``.

Each Tune trial is one gain point of one controller, scored on the tuning roads exactly as the
grid scores it (``benchmarks.tuning.points.score``: a_w and DLC per training road, relative to passive
0 A), but one seed realisation at a time: after k seeds it reports ``a_w_ratio`` and
``dlc_ratio`` of the first k seeds, so that the ASHA scheduler (``--asha``) can stop a poor point
after one or two realisations. After the last seed the figures equal the grid's for that point.

The searched value is ``objective = a_w_ratio + PENALTY * max(0, dlc_ratio - 1)`` (the grid's
DLC constraint as a penalty, for the samplers); the reported winner is chosen as the grid
chooses it: the lowest a_w_ratio among the finished points with dlc_ratio <= 1.

Searches: ``tune-grid`` (the registry's grid through Tune), ``random`` (Tune's own sampler over
the grid's ranges: log-uniform for positive gains, uniform when the grid holds 0, a choice for
names) and ``optuna`` (Optuna's TPE sampler, when installed). Tune keeps its experiment state
under ``<out>/tune/<controller>/``; ``--resume`` continues an interrupted search from it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers import registry
from mr_suspension_env.evaluation import evaluate_policy_on_suite
from mr_suspension_env.suites import TUNING_ROADS

from benchmarks.compare.catalogue import BENCHMARK_OBSERVATION
from benchmarks.execution.ray_backend import connect, require_ray
from benchmarks.execution.runner import Execution
from benchmarks.tuning.points import GRIDS, tuning_seeds

__all__ = ["SEARCHES", "PENALTY", "search_space", "trial", "search"]

SEARCHES = ("tune-grid", "random", "optuna")
#: Weight of the DLC-constraint violation in the searched objective.
PENALTY = 10.0


def search_space(grid: Mapping[str, Sequence[Any]], kind: str) -> dict[str, Any]:
    """Tune's space for a registry grid: the grid itself (``tune-grid``) or its ranges."""
    from ray import tune

    space = {}
    for name, values in grid.items():
        if kind == "tune-grid":
            space[name] = tune.grid_search(list(values))
        elif all(isinstance(v, str) for v in values):
            space[name] = tune.choice(list(values))
        elif min(values) > 0:
            space[name] = tune.loguniform(float(min(values)), float(max(values)))
        else:
            space[name] = tune.uniform(float(min(values)), float(max(values)))
    return space


def _figures(aw: list[np.ndarray], dlc: list[np.ndarray], ref_aw: np.ndarray, ref_dlc: np.ndarray) -> dict[str, float]:
    """The grid's ratios over the seeds so far (the per-road mean over seeds, as ``score``)."""
    mean_aw = np.stack(aw, axis=1).mean(axis=1)
    mean_dlc = np.stack(dlc, axis=1).mean(axis=1)
    a_w_ratio = float(np.mean(mean_aw / ref_aw))
    dlc_ratio = float(np.mean(mean_dlc / ref_dlc))
    return {"a_w_ratio": a_w_ratio, "dlc_ratio": dlc_ratio,
            "objective": a_w_ratio + PENALTY * max(0.0, dlc_ratio - 1.0)}


def trial(config: dict[str, Any], controller: str, n_seeds: int, ref_aw: np.ndarray, ref_dlc: np.ndarray) -> None:
    """One Tune trial: the gains in ``config`` scored seed by seed, each step reported."""
    from ray import tune

    seeds = tuning_seeds(n_seeds)
    aw: list[np.ndarray] = []
    dlc: list[np.ndarray] = []
    for k in range(n_seeds):
        result = evaluate_policy_on_suite(registry.factory(controller, **config), name=controller,
                                          cases=TUNING_ROADS, n_seeds=1, seeds=seeds[:, k:k + 1],
                                          env_kwargs={"observation": BENCHMARK_OBSERVATION})
        aw.append(result.metrics["body_acc_wk_rms"].astype(float)[:, 0])
        dlc.append(result.metrics["dlc"].astype(float)[:, 0])
        tune.report({"seeds": k + 1, **_figures(aw, dlc, ref_aw, ref_dlc)})


def search(controller: str, kind: str, n_seeds: int, ref_aw: np.ndarray, ref_dlc: np.ndarray, folder: Path, *,
           samples: int = 16, asha: bool = False, seed: int = 0, resume: bool = False,
           execution: Execution = Execution(backend="ray"),
           grid: Mapping[str, Sequence[Any]] | None = None) -> dict[str, Any]:
    """Run (or ``resume``) one Tune search of ``controller``'s gains over ``grid`` (default its
    registry grid; a part of it narrows the search); every finished trial's figures and the
    winner (the grid's rule). ``samples`` is the number of sampled points (ignored by
    ``tune-grid``, which tries each grid point once); the trials run on ``execution``'s Ray."""

    if kind not in SEARCHES:
        raise ValueError(f"unknown search {kind!r}; choose from {list(SEARCHES)}")
    if controller not in GRIDS:
        raise ValueError(f"{controller!r} has no tuning grid; choose from {list(GRIDS)}")
    grid = dict(GRIDS[controller] if grid is None else grid)
    unknown = sorted(set(grid) - set(GRIDS[controller]))
    if unknown or not grid:
        raise ValueError(f"{controller!r} tunes {list(GRIDS[controller])}; got {list(grid)}")
    require_ray()
    from ray import tune

    connect(execution.ray_address, execution.workers, execution.ray_timeout)
    trainable = tune.with_resources(tune.with_parameters(trial, controller=controller, n_seeds=n_seeds,
                                                         ref_aw=ref_aw, ref_dlc=ref_dlc), {"cpu": 1})
    folder = Path(folder).resolve()
    path = folder / controller
    if resume and tune.Tuner.can_restore(str(path)):
        tuner = tune.Tuner.restore(str(path), trainable, resume_errored=True)
    else:
        tuner = tune.Tuner(trainable, param_space=search_space(grid, kind),
                           tune_config=_tune_config(kind, samples, asha, n_seeds, seed),
                           run_config=tune.RunConfig(name=controller, storage_path=str(folder), verbose=0))
    results = tuner.fit()
    points = []
    for result in results:
        if result.error is not None or not result.metrics:
            continue
        gains = {name: result.config[name] for name in grid}
        points.append({"gains": gains, "seeds": int(result.metrics["seeds"]),
                       **{key: float(result.metrics[key]) for key in ("a_w_ratio", "dlc_ratio", "objective")}})
    points.sort(key=lambda p: (p["objective"], sorted(p["gains"].items(), key=str)))
    complete = [p for p in points if p["seeds"] == n_seeds and p["dlc_ratio"] <= 1.0]
    best = min(complete, key=lambda p: p["a_w_ratio"]) if complete else None
    return {"search": kind, "samples": None if kind == "tune-grid" else samples, "asha": asha, "seed": seed,
            "trials": len(points), "stopped_early": sum(p["seeds"] < n_seeds for p in points),
            "points": points, "best": best}


def _tune_config(kind: str, samples: int, asha: bool, n_seeds: int, seed: int) -> Any:
    """Tune's search algorithm and scheduler for ``kind``."""
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.basic_variant import BasicVariantGenerator

    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    if kind == "optuna":
        try:
            from ray.tune.search.optuna import OptunaSearch
            import optuna
        except ImportError as error:
            raise SystemExit("--search optuna needs Optuna: pip install 'mr-suspension-env[ray]'") from error
        algorithm = OptunaSearch(sampler=optuna.samplers.TPESampler(seed=seed))
    else:
        algorithm = BasicVariantGenerator(random_state=seed, max_concurrent=0)
    scheduler = (ASHAScheduler(time_attr="seeds", max_t=n_seeds, grace_period=1, reduction_factor=2)
                 if asha and n_seeds > 1 else None)
    return tune.TuneConfig(metric="objective", mode="min", search_alg=algorithm, scheduler=scheduler,
                           num_samples=1 if kind == "tune-grid" else samples,
                           trial_name_creator=lambda t: f"trial_{t.trial_id}",
                           trial_dirname_creator=lambda t: f"trial_{t.trial_id}")

