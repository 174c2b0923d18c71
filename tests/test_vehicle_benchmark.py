"""The benchmark on the half and full car: ``mr-compare-policies --vehicle``, the suite's
evaluation on vehicles, the three vehicles' headline table."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import mr_suspension_env  # noqa: F401  (registers the envs)
from benchmarks.compare import cli as compare_policies
from controllers.registry import get
from mr_suspension_env.evaluation import evaluate_policy_on_suite
from mr_suspension_env.seeds import evaluation_seed
from mr_suspension_env.suites import ROAD_CASES, suite_index

# one xdist worker runs every vehicle test: the vehicle kernel compiles once (about a minute)
pytestmark = pytest.mark.xdist_group("vehicles")


@pytest.fixture(scope="module")
def full_quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("compare-full")
    results = compare_policies.cli(["--vehicle", "full", "--quick", "--duration", "1.5", "--out", str(out),
                                    "--no-progress"])
    return out, results


@pytest.mark.slow
def test_full_quick_writes_consistent_files(full_quick) -> None:
    out, results = full_quick
    payload = json.loads((out / "results.json").read_text())
    assert set(payload["policies"]) == set(results) == {"passive-0A", "passive-3A", "skyhook", "sensitivity",
                                                          "modal-skyhook"}
    assert payload["config"]["arguments"]["vehicle"] == "full"
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    table = (out / "table.md").read_text()
    assert "a_v" in table and "dlc_max" in table and "roll_acc_we_rms" in table
    for row in rows:
        values = np.array(payload["policies"][row["policy"]]["metrics"][row["metric"]], dtype=float)
        c = payload["policies"][row["policy"]]["cases"].index(row["road"])
        assert float(row["mean"]) == pytest.approx(values[c].mean(), rel=1e-12)
        if row["metric"] == "a_v":
            assert f"{float(row['mean']):.3g} ±" in table
    assert {"dlc_fl", "dlc_fr", "dlc_rl", "dlc_rr", "dlc_max"} <= set(payload["policies"]["skyhook"]["metrics"])


@pytest.mark.slow
def test_full_quick_reproduces_its_files(full_quick, tmp_path: Path) -> None:
    out, _ = full_quick
    compare_policies.cli(["--vehicle", "full", "--quick", "--duration", "1.5", "--out", str(tmp_path), "--no-progress"])
    assert json.loads((out / "results.json").read_text())["policies"] == \
        json.loads((tmp_path / "results.json").read_text())["policies"]
    assert (out / "results.csv").read_text() == (tmp_path / "results.csv").read_text()


def test_the_suite_on_a_vehicle_is_the_single_env_on_each_seed() -> None:
    """The evaluation's vector env of a case gives, per seed, the single env's episode with that
    seed (a_v and a corner's DLC, bit for bit)."""
    cases = [ROAD_CASES["iso-C-72"], ROAD_CASES["bump-50mm"]]
    result = evaluate_policy_on_suite(get("skyhook").factory(), name="skyhook", cases=cases, n_seeds=2,
                                      vehicle="half", env_kwargs={"duration": 2.0})
    for c, case in enumerate(cases):
        for k in range(2):
            seed = evaluation_seed(suite_index(case.name), k)
            assert result.seeds[c, k] == seed
            env = gym.make("MRHalfCar-v0", road=case.road, duration=2.0).unwrapped
            policy = get("skyhook").make(env)
            obs, _ = env.reset(seed=int(seed))
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
                done = terminated or truncated
            metrics = info["episode_metrics"]
            assert metrics["a_v"] == result.metrics["a_v"][c, k]
            assert metrics["dlc_r"] == result.metrics["dlc_r"][c, k]


@pytest.mark.slow
def test_all_vehicles_side_by_side(tmp_path: Path) -> None:
    compare_policies.cli(["--vehicle", "all", "--roads", "bump-50mm", "--seeds", "1", "--duration", "1.5",
                          "--policies", "passive-0A", "skyhook", "modal-skyhook", "--out", str(tmp_path),
                          "--no-progress", "--limit", "off"])
    headline = (tmp_path / "headline.md").read_text()
    for vehicle in ("quarter", "half", "full"):
        assert (tmp_path / vehicle / "results.json").is_file()
        assert f"{vehicle}: " in headline
    row = next(line for line in headline.splitlines() if line.startswith("| modal-skyhook"))
    assert row.split("|")[2].strip() == "—"  # not on the quarter car
    quarter = json.loads((tmp_path / "quarter" / "results.json").read_text())["summary"]
    relative = next(r["relative"] for r in quarter if r["policy"] == "skyhook" and r["metric"] == "body_acc_wk_rms")
    sky = next(line for line in headline.splitlines() if line.startswith("| skyhook"))
    assert sky.split("|")[2].strip() == f"{relative:.3f}"


@pytest.mark.parametrize("vehicle", ["half", "full"])
def test_every_listed_policy_builds_on_the_vehicle_benchmark_env(vehicle: str) -> None:
    from benchmarks.compare.catalogue import benchmark_observation, env_kwargs_for, policy_factories, policy_names
    from mr_suspension_env.vehicles.vector_env import MRFullCarVectorEnv, MRHalfCarVectorEnv

    make_env = {"half": MRHalfCarVectorEnv, "full": MRFullCarVectorEnv}[vehicle]
    factories = policy_factories({})
    listed = policy_names({}, optional=True, vehicle=vehicle)
    assert "modal-skyhook" in listed and "skyhook" in listed
    for name in listed:
        env = make_env(2, duration=0.1, **env_kwargs_for(name, benchmark_observation(vehicle)))
        obs, _ = env.reset(seed=0)
        action, _ = factories[name](env).predict(obs)
        assert action.shape == (2, env.corners) and env.action_space.contains(action), name


def test_vehicle_mistakes_are_refused(tmp_path: Path, refused) -> None:
    refused(compare_policies.main, ["--vehicle", "full", "--limit", "on", "--out", str(tmp_path)],
            "--limit on", "quarter car's")
    refused(compare_policies.main, ["--vehicle", "half", "--policies", "mpc", "--out", str(tmp_path)],
            "unknown policy ['mpc'] on the half car")
    refused(compare_policies.main, ["--vehicle", "half", "--agent", "agents/ars_default", "--out", str(tmp_path)],
            "--agent", "quarter car's")
    refused(compare_policies.main, ["--vehicle", "boat", "--out", str(tmp_path)], "--vehicle")


@pytest.mark.slow
def test_the_tuner_on_a_vehicle_scores_a_v_and_every_corners_dlc(monkeypatch: pytest.MonkeyPatch) -> None:
    """On the half car a point's comfort ratio is its mean a_v over the training roads relative
    to passive 0 A, and its DLC ratio the worst corner's; the best is the feasible point with
    the lowest comfort ratio."""
    from benchmarks.tuning import points

    monkeypatch.setattr(points, "TUNING_ROADS", points.TUNING_ROADS[3:4])  # one road keeps it short
    monkeypatch.setattr(points, "vehicle_grids", lambda vehicle: {"modal-skyhook": {"zeta_heave": (0.2, 0.6),
                                                                                       "zeta_pitch": (0.3,)}})
    result = points.tune(["modal-skyhook"], 1, vehicle="half")
    entries = result["controllers"]["modal-skyhook"]["points"]
    ref_av, ref_dlc = np.array(result["reference"]["a_v"]), np.array(result["reference"]["dlc"])
    assert ref_dlc.shape == (1, 2)
    for entry in entries:
        av, dlc = points.score("modal-skyhook", entry["gains"], 1, "half")
        assert entry["a_v_ratio"] == pytest.approx(np.mean(av / ref_av), rel=1e-12)
        assert entry["dlc_ratio"] == pytest.approx(max(np.mean(dlc[:, 0] / ref_dlc[:, 0]),
                                                       np.mean(dlc[:, 1] / ref_dlc[:, 1])), rel=1e-12)
    feasible = [e for e in entries if e["dlc_ratio"] <= 1.0]
    best = result["controllers"]["modal-skyhook"]["best"]
    assert best == (min(feasible, key=lambda e: e["a_v_ratio"]) if feasible else None)


@pytest.mark.parametrize("vehicle", ["half", "full"])
def test_each_vehicle_runs_the_gains_tuned_on_it(vehicle: str) -> None:
    """The registry's gains per vehicle are the committed tuning record's winners
    (results/tuning-<vehicle>/tuning.json), and a law built on that vehicle uses them."""
    from benchmarks.compare.catalogue import benchmark_observation
    from controllers.registry import REGISTRY

    record = json.loads((Path(__file__).resolve().parent.parent / "results" / f"tuning-{vehicle}" /
                         "tuning.json").read_text())
    for name, entry in record["controllers"].items():
        spec = REGISTRY[name]
        best = entry["best"]["gains"] if entry["best"] else {}
        assert dict(spec.vehicle_gains.get(vehicle, {})) == best, name
        env = gym.make("MRFullCar-v0" if vehicle == "full" else "MRHalfCar-v0", duration=0.1,
                       **spec.env_kwargs(benchmark_observation(vehicle)))
        policy = spec.make(env)
        gains = policy.gains() if spec.whole_vehicle else policy.laws[0].gains()
        gains = {**gains, **gains.get("weights", {})}  # (the LQRs' gains are their cost weights)
        for gain, value in spec.defaults_for(vehicle).items():
            assert gains[gain] == value, (name, gain)
