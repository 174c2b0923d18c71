"""Tune every controller gain on training roads: best Wk-weighted comfort with DLC <= passive 0 A.

The procedure (rerunnable, deterministic):

* training roads: ISO 8608 classes B, C and D at 10, 20 and 30 m/s, ``--seeds`` realisations
  each, road seeds from the tuning range of the seed plan (``mr_suspension_env.seeds.tuning_seed``,
  disjoint from every training and evaluation seed);
* for each controller, a grid over its gains (``spec.grid`` of ``controllers.registry``: GRIDS);
  each grid point drives all training roads
  in one vector env with the default env settings (5 ms control, 10 s episodes);
* score: the mean over roads of a_w / a_w(passive 0 A) (ISO 2631-1 Wk-weighted RMS body
  acceleration); constraint: the mean over roads of DLC / DLC(passive 0 A) <= 1 (road holding no
  worse than the softest passive setting);
* the feasible grid point with the lowest score wins (ties: the earlier point).

The winners are the controllers' DEFAULT_* constants (copied by hand into the code, with this
script's output as the record); the paper's gains stay available as PAPER_*.

Writes ``tuning.json`` and ``tuning.md`` to ``--out`` (default ``runs/tuning/``, untracked;
``--update-reference`` writes the committed reference ``results/tuning/`` instead, with the
default options only).

    python -m benchmarks.tune_controllers [--seeds 3] [--out runs/tuning | --update-reference]
"""

from __future__ import annotations

import sys

if not __package__:  # run by path: the relative imports below need the package
    print("run it as `python -m benchmarks.tune_controllers`", file=sys.stderr)
    raise SystemExit(2)

import argparse
import itertools
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from controllers import registry
from mr_suspension_env.evaluation import RoadCase, evaluate_policy_on_suite
from mr_suspension_env.roads import ISO8608
from mr_suspension_env.seeds import TUNING_SEED_BASE, tuning_seed

from .compare_policies import BENCHMARK_OBSERVATION
from .execution import EXECUTION_DESTS, add_execution_arguments, execution_options, run_units
from .reporting import add_output_arguments, markdown_table, output_folder, provenance, write_atomic, write_json

TRAINING_ROADS: tuple[RoadCase, ...] = tuple(
    RoadCase(f"train-iso-{c}-{int(v)}", ISO8608(c, speed=v), f"ISO 8608 class {c} at {v:g} m/s")
    for c in "BCD" for v in (10.0, 20.0, 30.0))

#: Gains searched per controller (keyword -> values; the product of the values is searched): the
#: grids of the registry's tuned controllers.
GRIDS: dict[str, dict[str, Sequence[Any]]] = {name: dict(spec.grid) for name, spec in registry.REGISTRY.items()
                                              if spec.grid is not None}
#: The reference every score is relative to.
REFERENCE = "passive-0A"


def tuning_seeds(n_seeds: int) -> np.ndarray:
    """Road seeds (n_roads, n_seeds) of the tuning roads, from the seed plan's tuning range."""
    return np.array([[tuning_seed(c, k) for k in range(n_seeds)] for c in range(len(TRAINING_ROADS))])


def score(name: str, gains: dict[str, Any], n_seeds: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean a_w and DLC per training road (over the seeds)."""
    result = evaluate_policy_on_suite(registry.factory(name, **gains), name=name, cases=TRAINING_ROADS,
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


def tune(names: Sequence[str], n_seeds: int, progress: bool = False, **execution: Any) -> dict[str, Any]:
    """Every grid point through ``run_units`` (``execution``: its backend keywords); the feasible
    point with the lowest a_w ratio per controller (ties: the earlier point)."""
    points = grid_points(names, n_seeds)
    scores = run_units(score_point, points, progress=progress, desc="tuning points", **execution)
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


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.tune_controllers", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controllers", nargs="+", default=list(GRIDS), choices=list(GRIDS))
    parser.add_argument("--seeds", type=int, default=3, help="realisations per training road")
    add_output_arguments(parser, "tuning")
    add_execution_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    search = parser.add_argument_group("Ray Tune search (benchmarks.tune_search; writes search.json/.md)")
    search.add_argument("--search", choices=("grid", "tune-grid", "random", "optuna"), default="grid",
                        help="grid: the grid as run_units (default); tune-grid, random, optuna: Ray Tune")
    search.add_argument("--samples", type=int, default=16, help="sampled points per controller (default 16)")
    search.add_argument("--asha", action="store_true", help="stop poor points early (ASHA over the seeds)")
    search.add_argument("--search-seed", type=int, default=0, help="the sampler's seed (default 0)")
    search.add_argument("--resume", action="store_true", help="continue an interrupted search from <out>/tune/")
    args = parser.parse_args(argv)
    out = output_folder(parser, args, "tuning", ignore=(*EXECUTION_DESTS, "no_progress"))
    execution = execution_options(parser, args)
    if args.search != "grid":
        _tune_search(parser, args, out)
        return
    start = time.perf_counter()
    result = tune(args.controllers, args.seeds, progress=not args.no_progress, **execution)
    result["config"] = provenance({"controllers": args.controllers, "seeds": args.seeds,
                                   "roads": [case.name for case in TRAINING_ROADS],
                                   "seed_base": TUNING_SEED_BASE})
    write_json(out / "tuning.json", result)
    rows = []
    for name, entry in result["controllers"].items():
        best = entry["best"]
        rows.append([name, best["gains"] if best else "none feasible",
                     f"{best['a_w_ratio']:.3f}" if best else "-", f"{best['dlc_ratio']:.3f}" if best else "-"])
    text = ("# Tuned gains (training roads, DLC <= passive 0 A)\n\n"
            + markdown_table(["controller", "gains", "a_w / passive 0 A", "DLC / passive 0 A"], rows))
    write_atomic(out / "tuning.md", text)
    print(text)
    print(f"{time.perf_counter() - start:.0f} s")


def _tune_search(parser: argparse.ArgumentParser, args: argparse.Namespace, out: Path) -> None:
    """``--search tune-grid|random|optuna``: one Ray Tune search per controller; search.json/.md."""
    from .tune_search import search

    if args.backend != "ray":
        parser.error(f"--search {args.search} runs on Ray Tune: add --backend ray (and --ray-address to join a cluster)")
    if args.samples < 1:
        parser.error(f"--samples must be >= 1, got {args.samples}")
    start = time.perf_counter()
    reference = score_point((REFERENCE, (), args.seeds))
    result: dict[str, Any] = {"reference": {k: v.tolist() for k, v in reference.items()}, "controllers": {}}
    for name in args.controllers:
        entry = search(name, args.search, args.seeds, reference["a_w"], reference["dlc"], out / "tune",
                       samples=args.samples, asha=args.asha, seed=args.search_seed, resume=args.resume,
                       ray_address=args.ray_address, num_cpus=args.workers)
        result["controllers"][name] = entry
        print(f"{name}: {entry['trials']} trials ({entry['stopped_early']} stopped early), best {entry['best']}")
    result["config"] = provenance({"controllers": args.controllers, "seeds": args.seeds, "search": args.search,
                                   "samples": args.samples, "asha": args.asha, "search_seed": args.search_seed,
                                   "roads": [case.name for case in TRAINING_ROADS]})
    write_json(out / "search.json", result)
    rows = [[name, e["best"]["gains"] if e["best"] else "none feasible",
             f"{e['best']['a_w_ratio']:.3f}" if e["best"] else "-", f"{e['best']['dlc_ratio']:.3f}" if e["best"] else "-",
             e["trials"], e["stopped_early"]] for name, e in result["controllers"].items()]
    text = (f"# Ray Tune search ({args.search}; training roads, DLC <= passive 0 A)\n\n"
            + markdown_table(["controller", "gains", "a_w / passive 0 A", "DLC / passive 0 A", "trials",
                              "stopped early"], rows))
    write_atomic(out / "search.md", text)
    print(text)
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
