"""No run can lose or mix data, and nothing hangs: finished runs are refused unless replaced on
purpose, a resumed run keeps its configuration, one run at a time writes a folder, stored units
survive corruption, an interrupted ARS run resumes exactly, Ray fails within its timeout, a
killed driver leaves no workers behind, and sizes that cannot fit are refused up front."""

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

from benchmarks.compare import cli as compare
from benchmarks.execution.runner import Execution, run_units
from benchmarks.execution.store import RunLock, UnitStore, unit_key
from benchmarks.limit.rows import solve_limits, suite_units
from benchmarks.limit.units import LimitCache
from benchmarks.train.ars import cli as train_ars
from benchmarks.train.ars.search import ARSConfig, train
from mr_suspension_env.memory import AllocationRefused
from mr_suspension_env.roads import ISO8608
from mr_suspension_env.suites import RoadCase
from mr_suspension_env.vector_env import MRQuarterCarVectorEnv

ARS_TINY = ["--iterations", "2", "--directions", "2", "--top-directions", "2", "--roads", "3",
            "--episode-duration", "0.5", "--eval-every", "1", "--throughput-steps", "0", "--quiet"]
QUICK = ["--quick", "--no-progress", "--limit", "off", "--policies", "passive-0A", "--roads", "bump-50mm",
         "--seeds", "1", "--duration", "0.5"]


# ------------------------------------------------------------------------------ finished runs

@pytest.mark.slow
def test_a_new_ars_run_never_replaces_a_finished_one(tmp_path: Path, refused) -> None:
    assert train_ars.main([*ARS_TINY, "--out", str(tmp_path)]) == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    refused(train_ars.main, [*ARS_TINY, "--learning-rate", "0.1", "--out", str(tmp_path)],
            str(tmp_path), "finished", "--overwrite")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    assert train_ars.main([*ARS_TINY, "--learning-rate", "0.1", "--out", str(tmp_path), "--overwrite"]) == 0
    assert json.loads((tmp_path / "training.json").read_text())["config"]["learning_rate"] == 0.1


def test_resume_refuses_another_configuration_naming_the_fields(tmp_path: Path, refused) -> None:
    (tmp_path / "config.json").write_text(json.dumps(ARSConfig(**_tiny()).to_json()))
    (tmp_path / "checkpoint.json").write_text("{}")  # an interrupted run
    message = refused(train_ars.main, [*ARS_TINY, "--learning-rate", "0.2", "--resume", "--out", str(tmp_path)],
                      "--resume", "learning_rate: 0.05 -> 0.2")
    assert "delta_std" not in message  # only the fields that differ


@pytest.mark.slow
def test_sb3_runs_are_refused_over_a_finished_run_and_resumed_only_alike(tmp_path: Path, refused) -> None:
    pytest.importorskip("stable_baselines3")
    from benchmarks.train.sb3 import cli as train_agent

    tiny = ["--algo", "sac", "--total-steps", "64", "--num-envs", "2", "--eval-envs", "2", "--eval-freq", "0", "--net", "8",
            "--learning-starts", "32", "--batch-size", "16", "--buffer-size", "200", "--duration", "0.2",
            "--no-progress-bar", "--verbose", "0", "--held-out-seeds", "0", "--max-minutes", "0",
            "--throughput-steps", "0"]
    assert train_agent.main([*tiny, "--out", str(tmp_path)]) == 0
    model = (tmp_path / "model.zip").read_bytes()
    refused(train_agent.main, [*tiny, "--gamma", "0.9", "--out", str(tmp_path)], "finished", "--overwrite")
    assert (tmp_path / "model.zip").read_bytes() == model
    refused(train_agent.main, [*tiny, "--gamma", "0.9", "--resume", "--out", str(tmp_path)],
            "hyperparameters.gamma: 0.99 -> 0.9")
    assert train_agent.main(["--resume", "--total-steps", "96", "--out", str(tmp_path), "--verbose", "0",
                             "--no-progress-bar", "--held-out-seeds", "0", "--throughput-steps", "0"]) == 0
    assert json.loads((tmp_path / "training.json").read_text())["timesteps"] >= 96


def _tiny() -> dict:
    return dict(iterations=2, directions=2, top_directions=2, roads_per_iteration=3, episode_duration=0.5,
                eval_every=1, eval_envs=3)


# ------------------------------------------------------------------------------ one run a folder

def test_a_second_run_into_a_folder_in_use_is_refused_with_the_holders_pid(tmp_path: Path, refused) -> None:
    with RunLock(tmp_path):
        refused(compare.main, [*QUICK, "--out", str(tmp_path)], str(tmp_path), f"pid {os.getpid()}")
        refused(train_ars.main, [*ARS_TINY, "--out", str(tmp_path)], f"pid {os.getpid()}")
    compare.main([*QUICK, "--out", str(tmp_path)])  # the lock is released with its holder
    assert (tmp_path / "table.md").is_file()


def test_the_lock_dies_with_its_holder(tmp_path: Path) -> None:
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from benchmarks.execution.store import RunLock; "
                               f"RunLock({str(tmp_path)!r}).__enter__(); print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
    with pytest.raises(Exception, match=f"pid {holder.pid}"):
        RunLock(tmp_path).__enter__()
    holder.kill()
    holder.wait()
    with RunLock(tmp_path):
        pass


# ------------------------------------------------------------------------------ stored units

def _square(x: int) -> dict[str, np.ndarray]:
    return {"value": np.array(x * x)}


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage"])
def test_a_damaged_unit_is_reported_moved_aside_and_recomputed(tmp_path: Path, damage: str,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    store = UnitStore(tmp_path)
    keys = [unit_key(f"u{i}", {"i": i}) for i in range(3)]
    run_units(_square, range(3), store=store, keys=keys)
    path = store.path(keys[1])
    data = path.read_bytes()
    path.write_bytes({"truncated": data[:len(data) // 2], "empty": b"", "garbage": b"\x00\xff" * 50}[damage])
    capsys.readouterr()
    again = run_units(_square, range(3), store=store, keys=keys)
    assert [int(r["value"]) for r in again] == [0, 1, 4]
    err = capsys.readouterr().err
    assert str(path) in err and "computing it again" in err
    assert path.with_name(path.name + ".corrupt").is_file() and store.load(keys[1]) is not None


def test_a_unit_file_is_refused_under_another_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = UnitStore(tmp_path)
    store.save("a--1", {"value": np.array(1.0)})
    store.path("a--1").rename(store.path("b--2"))
    assert store.load("b--2") is None
    assert "holds the unit 'a--1', not 'b--2'" in capsys.readouterr().err


@pytest.mark.slow
def test_the_limit_cache_recomputes_a_corrupt_solution(tmp_path: Path) -> None:
    pytest.importorskip("casadi")
    units = suite_units([RoadCase("iso", ISO8608("C", speed=20.0), "")], [500], 1, 0.2, objectives=("body_acc_rms",))
    cache = LimitCache(tmp_path)
    first, _ = solve_limits(units, cache, Execution(workers=1))
    next(tmp_path.glob("*.npz")).write_bytes(b"")
    second, figures = solve_limits(units, cache, Execution(workers=1))
    assert figures["solved"] == 1 and figures["cache_hits"] == 0
    np.testing.assert_array_equal(first[0].currents, second[0].currents)


# ------------------------------------------------------------------------------ interrupted ARS

def test_an_interrupted_ars_run_resumes_to_the_same_weights(tmp_path: Path) -> None:
    config = ARSConfig(**{**_tiny(), "iterations": 4})
    whole = train(config)
    states = []

    def stop_at_the_second(iteration: int, record: dict) -> None:
        if iteration == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(config, stop_at_the_second, checkpoint=states.append)
    resumed = train(config, start=states[-1])
    assert states[-1].iteration == 2
    assert resumed.weights.tolist() == whole.weights.tolist()
    assert resumed.curve == whole.curve


@pytest.mark.slow
def test_mr_train_ars_keeps_its_progress_on_sigint_and_resumes(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "benchmarks.train.ars", "--iterations", "400", "--directions", "2",
               "--top-directions", "2", "--roads", "3", "--episode-duration", "0.5", "--eval-every", "1",
               "--throughput-steps", "0", "--quiet", "--out", str(tmp_path)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (tmp_path / "checkpoint.json").is_file() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=300)  # a loaded 2-core CI machine compiles slowly
    assert process.returncode == 130 and "--resume" in err
    done = json.loads((tmp_path / "checkpoint.json").read_text())["iteration"]
    assert 0 < done < 400
    shorter = [*command[:4], str(done + 2), *command[5:]]  # --iterations: finish soon after
    result = subprocess.run([*shorter, "--resume"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    record = json.loads((tmp_path / "training.json").read_text())
    assert record["status"] == "finished" and record["curve"]["iteration"][-1] == done + 2
    assert not (tmp_path / "checkpoint.json").exists()


# ------------------------------------------------------------------------------ nothing hangs

def test_an_unreachable_ray_address_fails_within_the_timeout(refused) -> None:
    pytest.importorskip("ray")
    started = time.monotonic()
    refused(compare.main, [*QUICK, "--backend", "ray", "--ray-address", "127.0.0.1:9", "--ray-timeout", "5"],
            "127.0.0.1:9")
    assert time.monotonic() - started < 15
    refused(compare.main, [*QUICK, "--backend", "ray", "--ray-address", "nonsense"], "HOST:PORT")


def test_ray_address_auto_without_a_cluster_is_one_line(refused, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    if subprocess.run(["ray", "status"], capture_output=True).returncode == 0:
        pytest.skip("a Ray cluster runs on this machine")
    refused(compare.main, [*QUICK, "--out", str(tmp_path), "--backend", "ray", "--ray-address", "auto"],
            "cannot connect to Ray at auto")


def _children(pid: int) -> set[int]:
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.add(int(entry.name))
    return found


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_a_killed_driver_leaves_no_worker_processes() -> None:
    driver = subprocess.Popen([sys.executable, "-c", "import time; from benchmarks.execution.runner import Execution, "
                               "run_units; run_units(time.sleep, [60, 60], Execution(backend='processes', workers=2))"])
    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while len(workers) < 2 and time.monotonic() < deadline:  # the two workers (and the resource tracker)
        workers = {pid for pid in _children(driver.pid)
                   if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")}
        time.sleep(0.1)
    assert len(workers) == 2
    driver.kill()
    driver.wait()
    deadline = time.monotonic() + 30  # a worker still starting takes the driver's death in when it has started
    while any(Path(f"/proc/{pid}").exists() for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [pid for pid in workers if Path(f"/proc/{pid}").exists()
             and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]
    assert alive == []


def test_sizes_that_cannot_fit_are_refused_before_allocating(refused, tmp_path: Path) -> None:
    with pytest.raises(AllocationRefused, match=r"needs about .* of memory"):
        MRQuarterCarVectorEnv(10 ** 9)
    with pytest.raises(AllocationRefused, match="preview_time / preview_points"):
        MRQuarterCarVectorEnv(4, observation=("road_preview",), preview_time=1e6, preview_points=10)
    refused(compare.main, ["--quick", "--duration", "1e6", "--out", str(tmp_path)], "needs about", "--duration")


def _describe(pid: int) -> str:
    """A process's state, parent and command line, for a failure message."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "gone"
    return f"state {stat[0]}, parent {stat[1]}: {command[:200]}"


def _ray_processes(driver: int) -> set[int]:
    from benchmarks.execution.watchdog import descendants

    return {pid for pid in descendants(driver)
            if "execution.watchdog" not in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")}


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_a_killed_driver_leaves_none_of_the_ray_it_started() -> None:
    """SIGKILL a driver whose units run on a Ray it started: its watchdog kills Ray's processes
    (some of Ray's agents outlive their raylet otherwise)."""
    pytest.importorskip("ray")
    driver = subprocess.Popen([sys.executable, "-c", "import time; from benchmarks.execution.runner import Execution, "
                               "run_units; run_units(time.sleep, [120, 120], Execution(backend='ray', workers=2))"])
    deadline = time.monotonic() + 120
    started: set[int] = set()
    while time.monotonic() < deadline:
        started |= _ray_processes(driver.pid)
        names = " ".join(Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace") for pid in started
                         if Path(f"/proc/{pid}").exists())
        if names.count("ray::_apply") >= 2 and "RuntimeEnvAgent" in names:  # both units running
            break
        time.sleep(0.5)
    assert len(started) >= 5, started
    driver.kill()
    driver.wait()
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{pid}").exists() for pid in started) and time.monotonic() < deadline:
        time.sleep(0.2)
    survivors = {pid: _describe(pid) for pid in started if Path(f"/proc/{pid}").exists()}
    assert survivors == {}


def _once_it_runs(pids: set[int], executable: Path, timeout: float = 20.0) -> int:
    """The one of ``pids`` that runs ``executable``, waited for: a child that bash has forked
    still runs bash until its exec."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in pids:
            if Path(f"/proc/{pid}/exe").resolve() == executable:
                return pid
        time.sleep(0.05)
    raise AssertionError(f"none of {sorted(pids)} ran {executable} within {timeout} s")


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_the_watchdog_adopts_the_orphans_started_after_its_last_record() -> None:
    """Ray's raylet dies with the driver, so a process it started after the watchdog's last
    poll is an orphan: adopted if it started since that poll and runs the driver's Python."""
    from benchmarks.execution.watchdog import _orphans_since, _stat, _ticks_now

    since = _ticks_now()
    launcher = subprocess.run(["bash", "-c", f"{sys.executable} -c 'import time; time.sleep(60)' >/dev/null 2>&1 & "
                               "sleep 60 >/dev/null 2>&1 & jobs -p"], capture_output=True, text=True, timeout=30)
    orphans = {int(pid) for pid in launcher.stdout.split()}
    try:
        python = _once_it_runs(orphans, Path(sys.executable).resolve())
        reaper = _stat(python)[0]
        assert set(_orphans_since(since, os.readlink(f"/proc/{python}/exe"), reaper)) >= {python}
        assert set(_orphans_since(since, os.readlink(f"/proc/{python}/exe"), reaper)) & (orphans - {python}) == set()
        assert python not in _orphans_since(_stat(python)[1] + 2, os.readlink(f"/proc/{python}/exe"), reaper)
    finally:
        for pid in orphans:
            os.kill(pid, signal.SIGKILL)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
def test_the_watchdog_also_kills_children_started_after_its_last_record() -> None:
    """A process the recorded ones started after the watchdog's last poll (a worker the raylet
    spawned just before the driver died) is found through its parent and killed too."""
    from benchmarks.execution.watchdog import _stat, _with_late_children, descendants

    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys, time; "
                               "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
                               "print(flush=True); time.sleep(60)"], stdout=subprocess.PIPE)
    try:
        parent.stdout.readline()  # the child has been started
        record = {parent.pid: _stat(parent.pid)[1]}  # the watchdog's last record: the parent only
        children = set(descendants(parent.pid))
        assert len(children) == 1
        assert set(_with_late_children(record)) == {parent.pid, *children}
        assert _with_late_children({parent.pid: record[parent.pid] + 1}) == []  # a reused pid is not ours
    finally:
        for pid in descendants(parent.pid):
            os.kill(pid, signal.SIGKILL)
        parent.kill()
        parent.wait()


_DRIVER = """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
watchdog = subprocess.Popen([sys.executable, "-m", "benchmarks.execution.watchdog", str(__import__("os").getpid())],
                            stdin=subprocess.PIPE, start_new_session=True)
time.sleep(1.0)  # a few of its polls
print(child.pid, flush=True)
if sys.argv[1] == "shutdown":
    watchdog.stdin.write(b"q"); watchdog.stdin.close(); watchdog.wait(10)
    print("done", flush=True)
time.sleep(60)
"""


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process table from /proc")
@pytest.mark.parametrize("ending", ["killed", "shutdown"])
def test_the_watchdog_kills_what_a_killed_driver_started_and_spares_a_clean_shutdown(ending: str) -> None:
    """SIGKILL a driver: its watchdog kills the process it started (however long the driver
    takes to die: it is not asked whether it lives). A driver that wrote the shutdown byte
    first keeps its processes."""
    driver = subprocess.Popen([sys.executable, "-c", _DRIVER, ending], stdout=subprocess.PIPE, text=True)
    child = int(driver.stdout.readline())
    try:
        if ending == "shutdown":
            assert driver.stdout.readline().strip() == "done"
        driver.kill()
        driver.wait()
        deadline = time.monotonic() + (20 if ending == "killed" else 2)  # (the watchdog polls every 0.2 s)
        while _alive(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _alive(child) == (ending == "shutdown")
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False
