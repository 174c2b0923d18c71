"""The benchmark scripts: compare_policies --quick writes consistent files; helpers behave."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import compare_policies, reporting


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("compare")
    results = compare_policies.cli(["--quick", "--out", str(out), "--no-progress"])
    return out, results


def test_quick_run_writes_consistent_files(quick_run) -> None:
    out, results = quick_run
    for name in ("table.md", "results.csv", "results.json"):
        assert (out / name).is_file()
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    payload = json.loads((out / "results.json").read_text())
    table = (out / "table.md").read_text()
    assert set(payload["policies"]) == set(results) == {"passive-0A", "passive-3A", "skyhook", "sensitivity"}
    assert payload["config"]["arguments"]["quick"] is True
    for row in rows:
        values = np.array(payload["policies"][row["policy"]]["metrics"][row["metric"]], dtype=float)
        c = payload["policies"][row["policy"]]["cases"].index(row["road"])
        assert float(row["mean"]) == pytest.approx(values[c].mean(), rel=1e-12)
        if row["policy"] == "passive-0A":
            relative = float(row["relative_to_passive-0A"])
            assert relative == pytest.approx(1.0) or math.isnan(relative)
    # the table's a_w entries are the CSV means
    for row in rows:
        if row["metric"] == "body_acc_wk_rms":
            assert f"{float(row['mean']):.3g} ±" in table
    assert (out / "relative_to_passive.png").is_file() and (out / "bump_time_histories.png").is_file()


def test_same_arguments_reproduce_the_same_numbers(quick_run, tmp_path: Path) -> None:
    out, _ = quick_run
    compare_policies.cli(["--quick", "--out", str(tmp_path), "--no-progress"])
    first = json.loads((out / "results.json").read_text())["policies"]
    second = json.loads((tmp_path / "results.json").read_text())["policies"]
    assert first == second
    assert (out / "results.csv").read_text() == (tmp_path / "results.csv").read_text()


def test_unknown_names_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="unknown policy"):
        compare_policies.cli(["--policies", "telepathy", "--out", str(tmp_path), "--no-progress"])
    with pytest.raises(SystemExit, match="unknown road"):
        compare_policies.cli(["--roads", "moon", "--out", str(tmp_path), "--no-progress"])


def test_every_listed_policy_builds_on_the_benchmark_env() -> None:
    from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

    env = MRQuarterCarVectorEnv(2, observation=compare_policies.BENCHMARK_OBSERVATION)
    obs, _ = env.reset(seed=0)
    for name, factory in compare_policies.policy_factories().items():
        action, _ = factory(env).predict(obs)
        assert action.shape == (2, 1), name


def test_atomic_write_leaves_no_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    reporting.write_atomic(target, "old")

    with pytest.raises(TypeError):
        reporting.write_atomic(target, 123)  # type: ignore[arg-type]
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_console_entry_point_is_installed() -> None:
    result = subprocess.run([sys.executable, "-m", "benchmarks.compare_policies", "--help"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "--quick" in result.stdout
