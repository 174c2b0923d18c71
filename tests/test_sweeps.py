"""Ray Tune sweeps: the tuning search scores points exactly as the grid does, samplers and ASHA
run, a finished search restores without rerunning; a training sweep interrupted mid-trial
resumes from Tune's checkpoint without retraining a finished chunk."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the sweeps need the ray extra: pip install -e '.[ray]'")
pytest.importorskip("ray.tune", reason="the sweeps need Ray Tune: pip install -e '.[ray]'")

from benchmarks.tuning import cli as tuning_cli  # noqa: E402
from benchmarks.tuning import points as tune_controllers  # noqa: E402
from benchmarks.tuning.search import search  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning")
    yield
    ray.shutdown()


@pytest.mark.slow
def test_tune_grid_equals_the_serial_grid_and_restores(local_ray, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    part = {"c_sky": (1000.0, 3000.0, 8000.0)}  # a part of the registry grid, to keep the test short
    monkeypatch.setitem(tune_controllers.GRIDS, "skyhook", part)  # the serial grid on the same part
    grid = tune_controllers.tune(["skyhook"], 2)
    ref = grid["reference"]
    first = search("skyhook", "tune-grid", 2, np.array(ref["a_w"]), np.array(ref["dlc"]), tmp_path, grid=part)
    serial = {p["gains"]["c_sky"]: (p["a_w_ratio"], p["dlc_ratio"]) for p in grid["controllers"]["skyhook"]["points"]
              if p["gains"]["c_sky"] in part["c_sky"]}
    assert first["trials"] == len(serial) == 3
    assert {p["gains"]["c_sky"]: (p["a_w_ratio"], p["dlc_ratio"]) for p in first["points"]} == serial
    feasible = {c: v for c, v in serial.items() if v[1] <= 1.0}
    assert first["best"]["gains"]["c_sky"] == min(feasible, key=lambda c: feasible[c][0])
    trials = sorted(p.name for p in (tmp_path / "skyhook").glob("trial_*"))
    again = search("skyhook", "tune-grid", 2, np.array(ref["a_w"]), np.array(ref["dlc"]), tmp_path, resume=True,
                   grid=part)
    assert again["points"] == first["points"]
    assert sorted(p.name for p in (tmp_path / "skyhook").glob("trial_*")) == trials  # nothing rerun


@pytest.mark.slow
def test_optuna_sampler_with_asha_stops_poor_points(local_ray, tmp_path: Path) -> None:
    pytest.importorskip("optuna", reason="the Optuna sampler needs optuna (the ray extra)")
    ref = tune_controllers.score_point((tune_controllers.REFERENCE, (), 2))
    result = search("skyhook", "optuna", 2, ref["a_w"], ref["dlc"], tmp_path, samples=4, asha=True)
    assert result["trials"] == 4
    low, high = min(tune_controllers.GRIDS["skyhook"]["c_sky"]), max(tune_controllers.GRIDS["skyhook"]["c_sky"])
    assert all(low <= p["gains"]["c_sky"] <= high for p in result["points"])
    finished = [p for p in result["points"] if p["seeds"] == 2]
    assert finished and result["stopped_early"] == 4 - len(finished)
    assert result["best"] is None or result["best"]["dlc_ratio"] <= 1.0


def test_search_needs_the_ray_backend(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        tuning_cli.main(["--search", "random", "--controllers", "skyhook", "--out", "unused"])
    assert "add --backend ray" in capsys.readouterr().err


def _sessions(folder: Path) -> list[dict]:
    return json.loads((folder / "training.json").read_text())["sessions"]


@pytest.mark.slow
def test_interrupted_training_sweep_resumes_from_the_tune_checkpoint(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3", reason="trials are SB3 runs (the rl extra)")
    command = [sys.executable, "-m", "benchmarks.train.sb3.sweep", "--seeds", "0", "--total-steps", "512",
               "--chunks", "2", "--out", str(tmp_path), "--workers", "1", "--",
               "--algo", "ppo", "--num-envs", "4", "--rollout-steps", "64", "--batch-size", "64",
               "--held-out-seeds", "0", "--throughput-steps", "0"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    while not list(tmp_path.glob("tune/sweep/trial_*/checkpoint_000000")) and time.monotonic() < deadline:
        assert process.poll() is None, "the sweep ended before its first checkpoint"
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)  # the driver and the Ray it started
    process.wait()
    time.sleep(2.0)  # a trial process that outlived the driver writes its SIGTERM checkpoint
    trial = tmp_path / "trials" / "seed=0"
    interrupted = _sessions(trial)
    assert interrupted[0]["start_step"] == 0 and interrupted[-1]["end_step"] < 512
    result = subprocess.run([*command[:command.index("--")], "--resume", *command[command.index("--"):]],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    sessions = _sessions(trial)
    assert sessions[:len(interrupted)] == interrupted
    # no session starts before the last one ended: no env step trained twice (a session killed
    # with the driver is not listed, but its checkpoint carries its steps on)
    assert all(later["start_step"] >= earlier["end_step"] for earlier, later in zip(sessions, sessions[1:]))
    assert sessions[len(interrupted)]["start_step"] >= interrupted[-1]["end_step"] > 0
    assert 512 <= sessions[-1]["end_step"] < 512 + 256  # PPO rounds up to whole rollouts (4 x 64)
    summary = json.loads((tmp_path / "sweep.json").read_text())
    assert [row["timesteps"] for row in summary["trials"]] == [512]
