"""The normalised score and its IQM with a stratified-bootstrap interval (benchmarks.scores)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from benchmarks.scores import iqm, iqm_interval, normalised_scores


def test_the_score_is_0_at_passive_and_100_at_the_limit():
    passive, limit = np.array([1.0, 2.0]), np.array([0.5, 1.0])
    assert normalised_scores(passive, passive, limit).tolist() == [0.0, 0.0]
    assert normalised_scores(limit, passive, limit).tolist() == [100.0, 100.0]
    assert normalised_scores([[0.75, 2.5]], passive, limit).tolist() == [[50.0, -50.0]]
    with pytest.raises(ValueError, match="below passive"):
        normalised_scores([1.0], [1.0], [1.0])


def test_iqm_is_the_mean_of_the_middle_half():
    x = np.arange(1.0, 9.0)  # 1..8: the middle half is 3..6
    assert iqm(x) == pytest.approx(4.5) == stats.trim_mean(x, 0.25)


def test_one_run_gives_the_point_and_a_constant_gives_no_spread():
    assert iqm_interval(np.array([[1.0, 2.0, 3.0, 4.0]])) .low == iqm_interval(np.array([[1.0, 2.0, 3.0, 4.0]])).high
    constant = iqm_interval(np.full((5, 9), 7.0))
    assert (constant.value, constant.low, constant.high) == (7.0, 7.0, 7.0)
    with pytest.raises(ValueError, match="runs, tasks"):
        iqm_interval(np.zeros(4))


def test_the_interval_covers_the_population_iqm_about_95_percent_of_the_time():
    """Independent check by simulation: normal scores per task around task means; the population
    IQM of the run-mean distribution is estimated by a very large sample. The stratified bootstrap's
    95 % interval should cover the IQM of the task-averaged truth in roughly 95 % of trials (a
    percentile bootstrap with 5 runs undercovers somewhat; accept 80-100 %)."""
    rng = np.random.default_rng(0)
    task_means = rng.normal(50.0, 15.0, 30)
    truth = stats.trim_mean(task_means[None, :] + rng.normal(0.0, 5.0, (20000, 30)), 0.25, axis=1).mean()
    covered = 0
    trials = 120
    for trial in range(trials):
        scores = task_means[None, :] + rng.normal(0.0, 5.0, (5, 30))
        interval = iqm_interval(scores, reps=400, seed=trial)
        covered += interval.low <= truth <= interval.high
    assert 0.8 <= covered / trials <= 1.0


def test_every_gap_table_carries_the_iqm_score():
    """The benchmark's gap table: an a_w score column (IQM [95 % CI]); the limit-wk row scores 100."""
    from benchmarks.compare.gap import gap_table, score_cell
    from mr_suspension_env.evaluation import EvaluationResult

    rng = np.random.default_rng(0)
    cases, seeds = ("a", "b", "c"), np.arange(12).reshape(3, 4)

    def row(name, a_w, rms):
        return EvaluationResult(name, cases, seeds, {"body_acc_wk_rms": a_w, "body_acc_rms": rms}, 0.005)

    passive = 1.0 + rng.uniform(0, 0.1, (3, 4))
    limit = passive - 0.2
    results = {"passive-0A": row("passive-0A", passive, passive), "law": row("law", passive - 0.1, passive - 0.05),
               "limit-wk": row("limit-wk", limit, passive - 0.1), "limit-rms": row("limit-rms", passive - 0.1, limit)}
    text = gap_table(results, "passive-0A", lambda name: "no")
    assert "a_w score, IQM [95 % CI]" in text
    law = next(line for line in text.splitlines() if line.startswith("| law "))
    assert law.endswith("| 50 [50, 50] |")
    assert score_cell(np.full((2, 3), np.nan)) == "n/a"
