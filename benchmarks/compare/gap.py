"""How much of the passive-to-limit improvement each policy achieves: tables, CSV rows, a plot.

The share of the gap of a policy on a metric J (a_w = body_acc_wk_rms against the ``limit-wk``
row, RMS z_s'' = body_acc_rms against ``limit-rms``) is (J_passive - J_policy) /
(J_passive - J_limit), per realisation (the same road and seed for the three), then the mean
and its 95 % Student-t interval over the seeds. Over the roads: per seed index the mean over
the roads, then the mean and interval over the seed indices. 0 is passive 0 A, 1 the limit.

The limit knows the whole road in advance (non-causal, offline); a preview policy knows the
road a short time ahead; a feedback law only what it measures. ``road_knowledge`` says which
(from ``controllers.registry``'s ``preview`` flag).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mr_suspension_env.evaluation import EvaluationResult, summarise

from benchmarks.limit.units import LIMIT_ROWS
from benchmarks.reporting import interval_text, markdown_table, write_atomic
from benchmarks.scores import iqm_interval

__all__ = ["GAP_METRICS", "gap_shares", "shares", "over_roads", "gap_table", "gap_rows", "gap_plot", "score_cell"]

#: metric -> (its limit row, its label).
GAP_METRICS: Mapping[str, tuple[str, str]] = {
    "body_acc_wk_rms": ("limit-wk", "a_w"),
    "body_acc_rms": ("limit-rms", "RMS z_s''"),
}


def gap_shares(passive: NDArray[np.float64], policy: NDArray[np.float64],
               limit: NDArray[np.float64]) -> NDArray[np.float64]:
    """The share of the passive-to-limit improvement a policy achieves, per realisation:
    (J_passive - J_policy) / (J_passive - J_limit), elementwise on paired arrays (same road,
    same seed). 0 is passive, 1 the limit, < 0 worse than passive; NaN where the limit is not
    better than passive (no gap to share)."""
    passive, policy, limit = (np.asarray(a, dtype=np.float64) for a in (passive, policy, limit))
    gap = passive - limit
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(gap > 0.0, (passive - policy) / gap, math.nan)


def shares(results: Mapping[str, EvaluationResult], reference: str, name: str,
           metric: str) -> np.ndarray:
    """Per-realisation shares of the gap (n_cases, n_seeds) of policy ``name`` on ``metric``."""
    limit = GAP_METRICS[metric][0]

    def values(row: str) -> np.ndarray:
        return results[row].metrics[metric].astype(np.float64)

    return gap_shares(values(reference), values(name), values(limit))


def _has_limits(results: Mapping[str, EvaluationResult], reference: str) -> bool:
    return reference in results and all(row in results for row in LIMIT_ROWS)


def over_roads(per_realisation: np.ndarray) -> tuple[float, float]:
    """Mean over the roads per seed index, then the mean and CI half-width over the seeds."""
    finite = np.isfinite(per_realisation).all(axis=1)
    return summarise(per_realisation[finite].mean(axis=0)) if finite.any() else (np.nan, np.nan)


def gap_rows(results: Mapping[str, EvaluationResult], reference: str) -> Iterator[tuple[Any, ...]]:
    """(policy, road, metric, mean share, CI half-width) per road and over the roads ("all")."""
    if not _has_limits(results, reference):
        return
    for name in results:
        if name == reference:
            continue
        for metric in GAP_METRICS:
            values = shares(results, reference, name, metric)
            for c, road in enumerate(results[name].cases):
                mean, half = summarise(values[c]) if np.isfinite(values[c]).all() else (np.nan, np.nan)
                yield name, road, metric, mean, half
            yield (name, "all", metric, *over_roads(values))


def _cell(mean: float, half: float) -> str:
    return interval_text(mean, half, ".2f", ".2f")


def gap_table(results: Mapping[str, EvaluationResult], reference: str,
              road_knowledge: Callable[[str], str]) -> str:
    """Markdown: each policy's share of the passive-to-limit gap on a_w and RMS z_s'' (mean
    over the roads ± 95 % CI), with what it knows of the road ahead (``road_knowledge(name)``);
    empty without the limit."""
    if not _has_limits(results, reference):
        return ""
    lines = [f"\n### Share of the {reference}-to-limit improvement (0 = {reference}, 1 = the limit; "
             "mean over roads ± 95 % CI over seeds)\n\n",
             "The limit rows are the offline optimal current sequences for a_w (limit-wk) and for RMS "
             "z_s'' (limit-rms), solved per road realisation and replayed through the env: they know "
             "the whole road in advance, so they bound every policy but are not the same contest as "
             "a feedback law. The column \"sees road ahead\" says which policies use road preview.\n\n"]
    header = ["policy", "sees road ahead", *(f"share on {label}" for _, label in GAP_METRICS.values()),
              "a_w score, IQM [95 % CI]"]
    rows = []
    for name in results:
        if name == reference:
            continue
        rows.append([name, road_knowledge(name), *(_cell(*over_roads(shares(results, reference, name, metric)))
                                                   for metric in GAP_METRICS),
                     score_cell(shares(results, reference, name, "body_acc_wk_rms"))])
    lines.append(markdown_table(header, rows))
    lines.append("\n\nThe a_w score is the share as a score per road realisation (0 = passive, 100 = the "
                 "limit), aggregated over roads and seeds by the interquartile mean, with a 95 % "
                 "stratified-bootstrap interval (seeds resampled within each road; `benchmarks.scores`).\n")
    return "".join(lines)


def score_cell(per_realisation: NDArray[np.float64]) -> str:
    """The IQM score [95 % CI] of per-realisation shares (n_cases, n_seeds), over the roads
    where every seed has a gap to share."""
    finite = np.isfinite(per_realisation).all(axis=1)
    if not finite.any():
        return "n/a"
    return iqm_interval(100.0 * per_realisation[finite].T).text()


def gap_plot(results: Mapping[str, EvaluationResult], reference: str, out: Path) -> bool:
    """``share_of_gap.png``: the share per road and policy on a_w and RMS z_s''; False if there
    is no limit in ``results`` or no matplotlib."""
    if not _has_limits(results, reference):
        return False
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    names = [name for name in results if name != reference and name not in LIMIT_ROWS]
    cases = list(results[reference].cases)
    fig, axes = plt.subplots(2, 1, figsize=(11, 8), sharex=True)
    for ax, (metric, (limit, label)) in zip(axes, GAP_METRICS.items()):
        for name in names:
            mean = np.nanmean(shares(results, reference, name, metric), axis=1)
            ax.plot(cases, np.maximum(mean, -1.0), marker="o", lw=1, label=name)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_ylim(-1.05, 1.1)
        ax.set_ylabel(f"share of the gap on {label}")
        ax.set_title(f"(J_{reference} - J) / (J_{reference} - J_{limit}), {label}; mean over seeds "
                     "(below -1 drawn at -1)", fontsize=9)
    axes[-1].tick_params(axis="x", rotation=60)
    if names:
        axes[0].legend(ncol=4, fontsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    write_atomic(out / "share_of_gap.png", buffer.getvalue())
    return True
