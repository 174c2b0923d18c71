"""The limit rows of the benchmark (``benchmarks.limit.rows``, ``benchmarks.compare.gap``): the cache
key covers every ingredient, a rerun solves nothing, the share of the gap is the hand-computed
ratio with per-seed pairing, and on the quick suite the limit is at least as good as every
feedback policy on its objective, replayed through the env."""

from __future__ import annotations

import json
import math
import operator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

pytest.importorskip("casadi", reason='the limit needs CasADi: pip install "mr-suspension-env[optimal]"')

from benchmarks.compare import catalogue, cli as compare_policies  # noqa: E402
from benchmarks.limit import units as limit  # noqa: E402
from benchmarks.compare.gap import GAP_METRICS, gap_rows, gap_shares, shares  # noqa: E402
from benchmarks.execution.runner import Execution, run_units  # noqa: E402
from benchmarks.limit.rows import benchmark_limit, solve_limits, suite_units  # noqa: E402
from benchmarks.limit.units import LIMIT_ROWS, LimitCache, LimitUnit, solve_unit  # noqa: E402
from mr_suspension_env import Bump, ISO8608, PolynomialMRDamper, QuarterCarParams  # noqa: E402
from mr_suspension_env.evaluation import EvaluationResult  # noqa: E402
from mr_suspension_env.suites import QUICK_SUITE, ROAD_SUITE, RoadCase  # noqa: E402

SOLVER_TOL = 1e-7   # relative slack on objectives compared with a solver's optimum
BASE = LimitUnit(ISO8608("C", speed=20.0), 3, "body_acc_rms", 1.0)


def test_the_cache_key_changes_with_each_ingredient(monkeypatch: pytest.MonkeyPatch) -> None:
    """Road, seed, objective, duration, both time steps, plant, damper, horizon handling,
    solver settings and the problem's version each give another key; the same unit the same."""
    variants = {
        "road": replace(BASE, road=ISO8608("D", speed=20.0)),
        "speed": replace(BASE, road=ISO8608("C", speed=25.0)),
        "seed": replace(BASE, seed=4),
        "objective": replace(BASE, objective="body_acc_wk_rms"),
        "duration": replace(BASE, duration=1.5),
        "sim_dt": replace(BASE, sim_dt=0.0005),
        "control_dt": replace(BASE, control_dt=0.01),
        "params": replace(BASE, params=QuarterCarParams(sprung_mass=400.0)),
        "damper": replace(BASE, damper=PolynomialMRDamper(v_fit=0.5)),
        "window": replace(BASE, window=0.5),
        "overlap": replace(BASE, window=0.5, overlap=0.2),
        "solver": replace(BASE, solver_options=(("ipopt.tol", 1e-8),)),
    }
    keys = {name: unit.key() for name, unit in variants.items()}
    base = BASE.key()
    assert base == LimitUnit(ISO8608("C", speed=20.0), 3, "body_acc_rms", 1.0).key()
    monkeypatch.setattr(limit, "FORMULATION", limit.FORMULATION + " (changed)")
    keys["formulation"] = BASE.key()
    assert len(set(keys.values()) | {base}) == len(keys) + 1, keys


def test_a_deterministic_road_is_one_realisation() -> None:
    bump = Bump(height=0.05, length=0.5, speed=10.0, start_distance=2.0)
    assert LimitUnit(bump, 1, "body_acc_rms", 1.0).key() == LimitUnit(bump, 2, "body_acc_rms", 1.0).key()
    units = suite_units([RoadCase("b", bump, ""), RoadCase("c", ISO8608("C"), "")], [500, 501], 3, 1.0)
    assert len(units) == 2 * 2 * 3 and len({unit.key() for unit in units}) == 2 * (1 + 3)


def test_a_rerun_reads_the_cache_and_solves_nothing(tmp_path: Path) -> None:
    """Two ISO seeds and a bump (three seeds, one realisation): three solves, each stored; the
    rerun calls the solver zero times and returns the same currents."""
    calls: list[LimitUnit] = []

    def counting(unit: LimitUnit):
        calls.append(unit)
        return solve_unit(unit)

    cases = [RoadCase("iso", ISO8608("C", speed=20.0), ""),
             RoadCase("bump", Bump(height=0.05, length=0.5, speed=10.0, start_distance=1.0), "")]
    units = suite_units(cases, [500, 501], 2, 0.3, objectives=("body_acc_rms",))
    cache = LimitCache(tmp_path / "cache")
    first, figures = solve_limits(units, cache, Execution(workers=1), solve=counting)
    assert len(calls) == 3 and figures["solved"] == 3 and figures["cache_hits"] == 0
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 3
    second, figures = solve_limits(units, cache, Execution(workers=1), solve=counting)
    assert len(calls) == 3 and figures["solved"] == 0 and figures["cache_hits"] == 3
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a.currents, b.currents)
        assert a.value == b.value and a.status == b.status
    np.testing.assert_array_equal(second[2].currents, second[3].currents)   # the bump, seeds 0 and 1


def test_long_units_keep_the_order_over_processes() -> None:
    values = [float(v) for v in range(7)]
    assert run_units(math.sqrt, values, Execution(workers=2), long=True) == [math.sqrt(v) for v in values]
    with pytest.raises(ValueError, match="workers"):
        Execution(workers=0)


def test_share_of_the_gap_is_the_hand_computed_ratio() -> None:
    passive, policy, limit = np.array([2.0, 1.0, 3.0]), np.array([1.5, 1.2, 2.0]), np.array([1.0, 0.5, 3.0])
    got = gap_shares(passive, policy, limit)
    assert got[0] == pytest.approx((2.0 - 1.5) / (2.0 - 1.0))
    assert got[1] == pytest.approx((1.0 - 1.2) / (1.0 - 0.5))
    assert math.isnan(got[2])   # no gap: the limit is not better than passive


def _result(name: str, values: dict[str, list[list[float]]]) -> EvaluationResult:
    arrays = {metric: np.array(v) for metric, v in values.items()}
    shape = next(iter(arrays.values())).shape
    return EvaluationResult(name, ("r0", "r1"), np.zeros(shape, dtype=np.int64), arrays, 0.005)


def test_shares_pair_each_seed_and_carry_a_student_t_interval() -> None:
    """Two roads x three seeds: the per-road share is the mean of the per-seed ratios (paired
    by seed) with a t interval; over the roads, per seed the mean over roads, then mean and t."""
    rng = np.random.default_rng(0)
    passive = rng.uniform(1.0, 2.0, (2, 3))
    limit = passive * rng.uniform(0.6, 0.9, (2, 3))
    policy = passive * rng.uniform(0.8, 1.0, (2, 3))
    results = {name: _result(name, {m: v.tolist() for m in GAP_METRICS})
               for name, v in (("passive-0A", passive), ("law", policy),
                               ("limit-wk", limit), ("limit-rms", limit))}
    by_hand = (passive - policy) / (passive - limit)
    np.testing.assert_allclose(shares(results, "passive-0A", "law", "body_acc_rms"), by_hand, rtol=1e-14)
    rows = {(p, r, m): (mean, half) for p, r, m, mean, half in gap_rows(results, "passive-0A")}
    t = stats.t.ppf(0.975, 2)
    for c, road in enumerate(("r0", "r1")):
        mean, half = rows[("law", road, "body_acc_wk_rms")]
        assert mean == pytest.approx(by_hand[c].mean(), rel=1e-12)
        assert half == pytest.approx(t * by_hand[c].std(ddof=1) / math.sqrt(3), rel=1e-12)
    per_seed = by_hand.mean(axis=0)
    mean, half = rows[("law", "all", "body_acc_wk_rms")]
    assert mean == pytest.approx(per_seed.mean(), rel=1e-12)
    assert half == pytest.approx(t * per_seed.std(ddof=1) / math.sqrt(3), rel=1e-12)
    assert rows[("limit-wk", "all", "body_acc_wk_rms")] == pytest.approx((1.0, 0.0), abs=1e-12)


def road_knowledge(name: str) -> str:
    return catalogue.road_knowledge(name, {}, tuple(LIMIT_ROWS))


def test_road_knowledge_names_the_limit_and_the_feedback_laws() -> None:
    assert road_knowledge("limit-wk") == road_knowledge("limit-rms") != road_knowledge("skyhook")
    assert "feedback" in road_knowledge("skyhook") and "non-causal" in road_knowledge("limit-wk")
    assert "preview" in road_knowledge("preview-lqr")


def test_bad_input_is_refused_with_the_fix() -> None:
    with pytest.raises(ValueError, match="body_acc_rms"):
        LimitUnit(ISO8608("C"), 1, "comfort", 1.0)
    with pytest.raises(ValueError, match="needs the seed"):
        LimitUnit(ISO8608("C"), None, "body_acc_rms", 1.0)
    with pytest.raises(ValueError, match="'auto', 'on' or 'off'"):
        benchmark_limit("maybe", [], [], 1, 1.0)


def test_auto_skips_a_cold_cache_and_names_the_option(tmp_path: Path) -> None:
    indices = [ROAD_SUITE.index(case) for case in QUICK_SUITE]
    rows, figures, note = benchmark_limit("auto", list(QUICK_SUITE), indices, 1, 0.2, tmp_path / "cache")
    assert rows == {} and figures is None and "--limit on" in note
    assert not (tmp_path / "cache").exists()


def _feedback_policies() -> list[str]:
    return [name for name in catalogue.policy_names({}) if "feedback" in road_knowledge(name)]


@pytest.mark.slow
def test_the_limit_beats_every_feedback_policy_on_the_quick_suite(tmp_path: Path) -> None:
    """mr-compare-policies --quick (1.2 s roads, 2 seeds) --limit on: per realisation, limit-wk's
    a_w and limit-rms's RMS z_s'' are at most every feedback policy's (within the solver's
    tolerance); the env replays the optimiser's objective to 1e-6; the share table, CSV and
    plot are written; a rerun on the same cache solves nothing and gives the same rows."""
    names = _feedback_policies()
    argv = ["--quick", "--duration", "1.2", "--policies", *names, "--limit", "on", "--workers", "1",
            "--limit-cache", str(tmp_path / "cache"), "--no-progress"]
    results = compare_policies.cli([*argv, "--out", str(tmp_path / "a")])
    assert set(LIMIT_ROWS) <= set(results)
    for row, objective in LIMIT_ROWS.items():
        bound = results[row].metrics[objective].astype(np.float64)
        for name in names:
            value = results[name].metrics[objective].astype(np.float64)
            assert np.all(bound <= value * (1.0 + SOLVER_TOL)), (row, name, bound, value)
    payload = json.loads((tmp_path / "a" / "results.json").read_text())
    assert payload["limit"]["replay_max_relative_error"] <= 1e-6 and not payload["limit"]["unsuccessful"]
    run = json.loads((tmp_path / "a" / "limit_run.json").read_text())
    assert run["solved"] == 6     # 2 ISO seeds + 1 bump, x 2 objectives
    table = (tmp_path / "a" / "table.md").read_text()
    assert "Share of the passive-0A-to-limit improvement" in table and "non-causal" in table
    assert (tmp_path / "a" / "share_of_gap.png").is_file() and (tmp_path / "a" / "share_of_gap.csv").is_file()

    again = compare_policies.cli(["--quick", "--duration", "1.2", "--policies", "passive-0A",
                                  "--limit-cache", str(tmp_path / "cache"), "--no-progress",
                                  "--out", str(tmp_path / "b")])            # --limit auto, warm cache
    rerun = json.loads((tmp_path / "b" / "limit_run.json").read_text())
    assert rerun["solved"] == 0 and rerun["cache_hits"] == 6
    for row in LIMIT_ROWS:
        assert all(map(operator.eq, (again[row].metrics[m].tolist() for m in GAP_METRICS),
                       (results[row].metrics[m].tolist() for m in GAP_METRICS)))


def test_the_suite_indices_are_the_evaluation_cases() -> None:
    """The limit units use the evaluation seeds of the very cases the policies drive."""
    from mr_suspension_env.evaluation import evaluation_seed

    index = [case.name for case in ROAD_SUITE].index("iso-C-72")
    units = suite_units([ROAD_SUITE[index]], [index], 2, 1.0, objectives=("body_acc_rms",))
    assert [unit.seed for unit in units] == [evaluation_seed(index, 0), evaluation_seed(index, 1)]
