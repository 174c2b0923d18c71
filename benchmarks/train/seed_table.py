"""The seed table of a trained agent: each training run's held-out a_w and DLC on the benchmark's
held-out ISO 8608 B-D roads, beside passive 0 A, tuned skyhook and the offline limit on the same
realisations, with confidence half-widths and the shares of the gaps (one table for the ARS and
the SB3 agents alike)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from benchmarks.reporting import REPOSITORY, display_path, interval_text, markdown_table
from benchmarks.scores import iqm_interval, normalised_scores
from benchmarks.train.held_out import AGENT, evaluate_agent
from mr_suspension_env.suites import HELD_OUT_SUITE

__all__ = ["BENCHMARK_RESULTS", "LIMIT_ROW", "SAME_REALISATION", "benchmark_limit", "ci95_half_width", "seed_table"]

#: The benchmark's committed results (``mr-compare-policies --update-reference``): their
#: ``limit-wk`` row, the offline a_w optimum of each realisation, is the seed table's limit.
BENCHMARK_RESULTS = REPOSITORY / "results" / "compare" / "results.json"
LIMIT_ROW = "limit-wk"
#: Relative agreement of skyhook's a_w that identifies the benchmark's realisations as the seed table's.
SAME_REALISATION = 1e-10


def benchmark_limit(cases: Sequence[str], n_seeds: int, skyhook_a_w: Sequence[float],
                    path: Path = BENCHMARK_RESULTS) -> tuple[dict[str, Any] | None, str]:
    """The benchmark's offline a_w optimum (``LIMIT_ROW`` of ``path``) on the first ``n_seeds``
    realisations of each of ``cases``, with a_w of every realisation (case-major) and the mean
    DLC, and why not (None and the reason) if the file lacks them or solved other realisations:
    its tuned skyhook must give ``skyhook_a_w`` (the seed table's, case-major) to ``SAME_REALISATION``."""
    if not path.is_file():
        return None, f"no {display_path(path)}"
    policies = json.loads(path.read_text(encoding="utf-8"))["policies"]
    if LIMIT_ROW not in policies or "skyhook" not in policies:
        return None, f"{display_path(path)} has no {LIMIT_ROW} or skyhook row"
    rows = {}
    for name in (LIMIT_ROW, "skyhook"):
        row = policies[name]
        if not set(cases) <= set(row["cases"]) or len(row["seeds"][0]) < n_seeds:
            return None, f"{display_path(path)}'s {name} row lacks some of the {len(cases)} cases x {n_seeds} seeds"
        index = [row["cases"].index(case) for case in cases]
        rows[name] = {key: np.asarray(row["metrics"][key])[index, :n_seeds] for key in ("body_acc_wk_rms", "dlc")}
    # the same realisations give the same skyhook a_w to the last bits of the machine's arithmetic
    # (another CPU's vector code may differ there, ~1e-13); other realisations differ by far more
    if not np.allclose(rows["skyhook"]["body_acc_wk_rms"].ravel(), np.asarray(skyhook_a_w), rtol=SAME_REALISATION,
                       atol=0.0):
        return None, f"{display_path(path)} was run on other realisations or another env (its skyhook differs)"
    limit = rows[LIMIT_ROW]
    return {"a_w_mean": float(limit["body_acc_wk_rms"].mean()), "dlc_mean": float(limit["dlc"].mean()),
            "a_w_all": limit["body_acc_wk_rms"].ravel().tolist()}, ""


def ci95_half_width(values: NDArray[np.float64]) -> float:
    """The 95 % confidence half-width of the mean of ``values`` (Student t); NaN for fewer than two."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))


def seed_table(folders: Mapping[int, Path], n_seeds: int = 5, results: Path = BENCHMARK_RESULTS,
               rival: Path | None = None) -> tuple[str, dict[str, Any]]:
    """Held-out a_w and DLC of each run (folder per seed) on ``HELD_OUT_SUITE`` (benchmark seeds,
    ``n_seeds`` per case) beside passive 0 A, tuned skyhook and, from the benchmark's ``results``
    on the same realisations, the limit; with two 95 % confidence half-widths (Student t) of the
    runs' mean a_w: across the runs, and of the paired difference to skyhook across the road
    realisations (every row drives the same ones); and the share of the skyhook-to-limit and the
    passive-to-limit gaps the runs close (of the means); with the limit, the normalised score (0
    passive, 100 limit, per realisation) as an IQM over runs and realisations with its stratified
    bootstrap interval (``benchmarks.scores``). ``rival``: another agent's ``SEEDS.json`` on the same
    realisations, compared with these runs by the paired difference of the runs' means."""
    references: dict[str, dict[str, Any]] = {}
    runs: dict[int, dict[str, Any]] = {}
    for seed, folder in folders.items():
        results_of = evaluate_agent(folder, () if references else ("passive-0A", "skyhook"), n_seeds=n_seeds,
                                    cases=HELD_OUT_SUITE)
        runs[seed] = results_of.pop(AGENT)
        references = references or results_of
    keep = ("a_w_mean", "dlc_mean", "a_w_all")
    runs = {seed: {k: r[k] for k in keep} for seed, r in runs.items()}
    references = {name: {k: r[k] for k in keep} for name, r in references.items()}
    limit, no_limit = benchmark_limit(HELD_OUT_SUITE, n_seeds, references["skyhook"]["a_w_all"], results)
    if limit is not None:
        references[LIMIT_ROW] = limit
    a_w = np.array([r["a_w_mean"] for r in runs.values()])
    paired = np.mean([r["a_w_all"] for r in runs.values()], axis=0) - np.asarray(references["skyhook"]["a_w_all"])
    summary = {"a_w_mean": float(a_w.mean()), "a_w_ci95_half_width_across_runs": ci95_half_width(a_w),
               "margin_to_skyhook": -float(paired.mean()),
               "paired_ci95_half_width_across_roads": ci95_half_width(paired),
               "dlc_max": max(r["dlc_mean"] for r in runs.values()), "dlc_passive": references["passive-0A"]["dlc_mean"],
               "n_seeds_per_case": n_seeds, "cases": list(HELD_OUT_SUITE)}
    if limit is not None:
        for start, row in (("skyhook", "skyhook"), ("passive", "passive-0A")):
            top, bottom = references[row]["a_w_mean"], limit["a_w_mean"]
            summary[f"share_of_{start}_to_limit_gap"] = float((top - a_w.mean()) / (top - bottom))
            summary[f"share_of_{start}_to_limit_gap_per_run"] = ((top - a_w) / (top - bottom)).tolist()
    rows = [[f"run seed {s}", f"{r['a_w_mean']:.4f}", f"{r['dlc_mean']:.4f}"] for s, r in runs.items()]
    rows += [[f"**mean of {len(a_w)} runs**", f"**{interval_text(a_w.mean(), summary['a_w_ci95_half_width_across_runs'], '.4f', '.4f')}**",
              f"max {summary['dlc_max']:.4f}"]]
    rows += [[name, f"{r['a_w_mean']:.4f}", f"{r['dlc_mean']:.4f}"] for name, r in references.items()]
    note = (f"\nMean a_w [m/s^2] and DLC over the benchmark's held-out ISO 8608 B-D roads at 36-108 km/h "
            f"({len(HELD_OUT_SUITE)} cases x {n_seeds} evaluation seeds, the same realisations for every row); "
            "± is the 95 % confidence half-width across the runs (Student t). Tuned skyhook minus the "
            f"runs' mean: {summary['margin_to_skyhook']:+.4f} m/s^2, paired over the {paired.size} road "
            f"realisations: ± {summary['paired_ci95_half_width_across_roads']:.4f}.\n")
    if limit is not None:
        shares = [f"{100 * x:.0f}" for x in summary["share_of_skyhook_to_limit_gap_per_run"]]
        note += (f"\n{LIMIT_ROW} is the offline a_w optimum of each realisation, from the benchmark's "
                 f"{display_path(results)}. The runs' mean closes "
                 f"{100 * summary['share_of_skyhook_to_limit_gap']:.0f} % of the skyhook-to-limit gap (the runs "
                 f"{', '.join(shares)} %) and {100 * summary['share_of_passive_to_limit_gap']:.0f} % of the "
                 "passive-to-limit gap.\n")
        scores = normalised_scores([r["a_w_all"] for r in runs.values()], references["passive-0A"]["a_w_all"],
                                   limit["a_w_all"])
        interval = iqm_interval(scores)
        summary["normalised_score_iqm"] = {"value": interval.value, "low": interval.low, "high": interval.high}
        note += (f"\nNormalised score (0 = passive 0 A, 100 = {LIMIT_ROW}, per realisation): IQM over the "
                 f"{scores.shape[0]} runs x {scores.shape[1]} realisations {interval.text()} (95 % stratified "
                 "bootstrap interval).\n")
    else:
        note += f"\nNo limit row: {no_limit}.\n"
    if rival is not None:
        note += _rival_note(rival, runs, references, summary)
    return markdown_table(["policy", "a_w", "DLC"], rows) + note, {"runs": {str(s): r for s, r in runs.items()},
                                                                   "references": references, "summary": summary}


def _rival_note(rival: Path, runs: Mapping[int, Mapping[str, Any]], references: Mapping[str, Mapping[str, Any]],
                summary: dict[str, Any]) -> str:
    """The paired comparison with another agent's seed table (its runs' mean a_w per realisation)."""
    if not rival.is_file():
        return f"\nNo comparison with {display_path(rival)}: no such file.\n"
    other = json.loads(rival.read_text(encoding="utf-8"))
    skyhook = np.asarray(references["skyhook"]["a_w_all"])
    theirs_skyhook = np.asarray(other["references"]["skyhook"]["a_w_all"])
    if theirs_skyhook.shape != skyhook.shape or not np.allclose(theirs_skyhook, skyhook, rtol=SAME_REALISATION,
                                                                atol=0.0):
        return f"\nNo comparison with {display_path(rival)}: it was scored on other realisations.\n"
    theirs = np.mean([r["a_w_all"] for r in other["runs"].values()], axis=0)
    ours = np.mean([r["a_w_all"] for r in runs.values()], axis=0)
    paired = ours - theirs
    name = rival.parent.name
    summary["rival"] = {"agent": name, "a_w_mean": float(theirs.mean()), "margin": -float(paired.mean()),
                        "paired_ci95_half_width_across_roads": ci95_half_width(paired)}
    return (f"\n`{name}` (its {len(other['runs'])} runs, the same realisations) averages {theirs.mean():.4f} m/s^2; "
            f"it minus these runs' mean: {-paired.mean():+.4f} m/s^2, paired over the {paired.size} realisations: "
            f"± {summary['rival']['paired_ci95_half_width_across_roads']:.4f}.\n")
