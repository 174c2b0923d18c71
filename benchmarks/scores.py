"""The normalised score and its aggregate: 0 = passive 0 A, 100 = the offline limit, per road
realisation; the interquartile mean (IQM) over runs and realisations with a stratified-bootstrap
95 % confidence interval (Agarwal et al., "Deep RL at the edge of the statistical precipice",
NeurIPS 2021: rliable's method).

rliable computes the same (``rliable.metrics.aggregate_iqm`` and
``rliable.library.get_interval_estimates``, tested equal in the point estimate and close in the
interval); this module needs only numpy and SciPy, where rliable brings arch, statsmodels and
seaborn into the install.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

__all__ = ["normalised_scores", "iqm", "IQMInterval", "iqm_interval"]


def normalised_scores(a_w: ArrayLike, passive: ArrayLike, limit: ArrayLike) -> NDArray[np.float64]:
    """100 (passive - a_w) / (passive - limit) per realisation (the last axis): 0 is passive
    0 A, 100 the offline limit, negative worse than passive. ``a_w`` (runs, realisations) or
    (realisations,); ``passive`` and ``limit`` (realisations,), with limit < passive."""
    top, bottom = np.asarray(passive, np.float64), np.asarray(limit, np.float64)
    if np.any(top - bottom <= 0.0):
        raise ValueError("the limit must lie below passive 0 A on every realisation")
    return 100.0 * (top - np.asarray(a_w, np.float64)) / (top - bottom)


def iqm(scores: ArrayLike) -> float:
    """The interquartile mean of all scores (the mean of the middle 50 %)."""
    return float(stats.trim_mean(np.asarray(scores, np.float64).ravel(), 0.25))


@dataclass(frozen=True)
class IQMInterval:
    """An IQM and its 95 % stratified-bootstrap confidence interval."""

    value: float
    low: float
    high: float

    def text(self, digits: int = 0) -> str:
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def iqm_interval(scores: ArrayLike, reps: int = 2000, seed: int = 0, confidence: float = 0.95) -> IQMInterval:
    """IQM of ``scores`` (runs, tasks) and its percentile interval over ``reps`` stratified
    bootstrap resamples: each task's column resamples its runs with replacement (the tasks, here
    road realisations, are the strata). With one run the interval is the point (no spread to
    resample)."""
    x = np.asarray(scores, np.float64)
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be (runs, tasks), got shape {x.shape}")
    runs, tasks = x.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    resampled = np.take_along_axis(np.broadcast_to(x, (reps, runs, tasks)), picks, axis=1)
    values = stats.trim_mean(resampled.reshape(reps, -1), 0.25, axis=1)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return IQMInterval(iqm(x), float(low), float(high))
