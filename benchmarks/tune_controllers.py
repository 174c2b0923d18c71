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
from typing import Any

import numpy as np

from controllers import registry
from mr_suspension_env.evaluation import RoadCase, evaluate_policy_on_suite
from mr_suspension_env.roads import ISO8608
from mr_suspension_env.seeds import TUNING_SEED_BASE, tuning_seed

from .compare_policies import BENCHMARK_OBSERVATION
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


def tune(names: Sequence[str], n_seeds: int) -> dict[str, Any]:
    ref_aw, ref_dlc = score(REFERENCE, {}, n_seeds)
    out: dict[str, Any] = {"reference": {"a_w": ref_aw.tolist(), "dlc": ref_dlc.tolist()}, "controllers": {}}
    for name in names:
        grid = GRIDS[name]
        points = []
        for values in itertools.product(*grid.values()):
            gains = dict(zip(grid, values))
            aw, dlc = score(name, gains, n_seeds)
            points.append({"gains": gains, "a_w_ratio": float(np.mean(aw / ref_aw)),
                           "dlc_ratio": float(np.mean(dlc / ref_dlc))})
        feasible = [p for p in points if p["dlc_ratio"] <= 1.0]
        best = min(feasible, key=lambda p: p["a_w_ratio"]) if feasible else None
        out["controllers"][name] = {"grid": {k: list(v) for k, v in grid.items()}, "points": points, "best": best}
        print(f"{name}: best {best}")
    return out


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.tune_controllers", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controllers", nargs="+", default=list(GRIDS), choices=list(GRIDS))
    parser.add_argument("--seeds", type=int, default=3, help="realisations per training road")
    add_output_arguments(parser, "tuning")
    args = parser.parse_args(argv)
    out = output_folder(parser, args, "tuning")
    start = time.perf_counter()
    result = tune(args.controllers, args.seeds)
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


if __name__ == "__main__":
    main()
