"""The execution layer: serial and Ray backends give the same result files; a killed Ray worker's
unit is retried; an interrupted run resumes from its stored units without recomputing any."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from benchmarks.compare import cli as compare_policies
from benchmarks.execution.runner import Execution, run_units
from benchmarks.execution.store import UnitStore, unit_key

COMPARED = ("results.csv", "results.json", "table.md")
QUICK = ["--quick", "--no-progress", "--limit", "off"]


def _square(x: int) -> dict[str, np.ndarray]:
    return {"value": np.array(x * x), "pid": np.array(os.getpid())}


def _files(folder: Path) -> dict[str, bytes]:
    return {name: (folder / name).read_bytes() for name in COMPARED}


@pytest.fixture(scope="module")
def serial_quick(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("serial")
    compare_policies.cli([*QUICK, "--out", str(out)])
    return _files(out)


def test_serial_results_in_input_order_and_stored(tmp_path: Path) -> None:
    store = UnitStore(tmp_path)
    keys = [unit_key(f"u{i}", {"i": i}) for i in range(5)]
    first = run_units(_square, range(5), store=store, keys=keys, first=[3, 4])
    assert [int(r["value"]) for r in first] == [0, 1, 4, 9, 16]
    assert sorted(p.stem for p in tmp_path.glob("*.npz")) == sorted(keys)
    again = run_units(_square, range(5), store=store, keys=keys)  # all loaded, none run
    assert all(np.array_equal(a["value"], b["value"]) for a, b in zip(first, again))
    assert again[0]["value"].dtype == first[0]["value"].dtype
    assert store.prune(keys[:2]) == 3 and len(list(tmp_path.glob("*.npz"))) == 2


def test_bad_arguments_are_refused_with_the_fix(refused) -> None:
    with pytest.raises(ValueError, match="choose from"):
        Execution(backend="threads")
    with pytest.raises(ValueError, match="--backend ray"):
        Execution(ray_address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="one per unit"):
        run_units(_square, [1, 2], store=UnitStore("unused"), keys=["a"])
    with pytest.raises(TypeError, match="an Execution"):
        run_units(_square, [1], "serial")
    refused(compare_policies.main, [*QUICK, "--ray-address", "auto"], "--backend ray")
    # the --workers of a Ray started here would be ignored by a cluster
    refused(compare_policies.main, [*QUICK, "--backend", "ray", "--ray-address", "auto", "--workers", "2"],
            "own CPUs", "drop --workers")
    refused(compare_policies.main, [*QUICK, "--workers", "0"], "--workers", ">= 1, got 0")


@pytest.mark.slow
def test_processes_backend_matches_serial() -> None:
    serial = run_units(_square, range(4))
    processes = run_units(_square, range(4), Execution(backend="processes", workers=2))
    assert [int(r["value"]) for r in processes] == [int(r["value"]) for r in serial]
    assert {int(r["pid"]) for r in processes} != {os.getpid()}


@pytest.mark.slow
def test_unit_split_does_not_change_the_files(serial_quick: dict[str, bytes], tmp_path: Path) -> None:
    compare_policies.cli([*QUICK, "--out", str(tmp_path), "--unit-roads", "1"])
    assert _files(tmp_path) == serial_quick


def _unit_files(folder: Path) -> dict[str, int]:
    return {path.name: path.stat().st_mtime_ns for path in (folder / "units").glob("*.npz")}


@pytest.mark.slow
def test_interrupted_run_resumes_without_recomputing(serial_quick: dict[str, bytes], tmp_path: Path) -> None:
    """Kill a serial run after its first stored units; the rerun loads them and computes the rest."""
    command = [sys.executable, "-m", "benchmarks.compare.cli", *QUICK, "--out", str(tmp_path),
               "--unit-roads", "1"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(_unit_files(tmp_path)) < 3 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    process.kill()
    process.wait()
    before = _unit_files(tmp_path)
    assert 3 <= len(before) < 8, f"the run was not stopped half-way ({len(before)} of 8 units stored)"
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    after = _unit_files(tmp_path)
    assert len(after) == 8
    assert {name: after[name] for name in before} == before  # stored units were not rewritten
    assert f"{len(before)} of 8 units resumed from" in result.stdout
    assert _files(tmp_path) == serial_quick


ray = pytest.importorskip("ray", reason="the Ray tests need the ray extra: pip install -e '.[ray]'")
# Ray workers cannot import this test module: ship its functions by value
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def two_nodes() -> Iterator[str]:
    """The address of a two-node Ray cluster (one CPU each), shared by the tests that run on a
    cluster at an address (starting one costs more than what most of them check)."""
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        cluster.add_node(num_cpus=1)
        yield cluster.address
    finally:
        cluster.shutdown()


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_ray_two_node_cluster_writes_the_serial_files(serial_quick: dict[str, bytes], two_nodes: str,
                                                      tmp_path: Path) -> None:
    try:
        ray.init(address=two_nodes, logging_level="warning")
        compare_policies.cli([*QUICK, "--out", str(tmp_path), "--backend", "ray", "--ray-address",
                              two_nodes, "--unit-roads", "1"])
        assert _files(tmp_path) == serial_quick
        nodes = {int(r["node"]) for r in run_units(_node_of, range(6), Execution(backend="ray"))}
        assert len(nodes) == 2, "the units did not run on both nodes"
    finally:
        ray.shutdown()


def _node_of(_: int) -> dict[str, np.ndarray]:
    time.sleep(1.5)  # long enough that both nodes take units, even on a loaded machine
    node = ray.get_runtime_context().get_node_id()
    return {"node": np.array(int(node[:12], 16))}


def _kill_first_running_unit(stop: threading.Event, killed: list[int]) -> None:
    """SIGKILL the first Ray worker seen running a benchmark unit (its process title)."""
    while not stop.is_set() and not killed:
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                title = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if title.startswith(b"ray::_apply"):
                os.kill(int(entry.name), signal.SIGKILL)
                killed.append(int(entry.name))
                return
        time.sleep(0.002)


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="finds the worker through /proc")
def test_ray_local_with_a_killed_worker_writes_the_serial_files(serial_quick: dict[str, bytes],
                                                                tmp_path: Path) -> None:
    """Ray started by the command (2 CPUs); one worker SIGKILLed during its unit: the unit is
    retried and the files are the serial run's."""
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_first_running_unit, args=(stop, killed), daemon=True)
    killer.start()
    try:
        compare_policies.cli([*QUICK, "--out", str(tmp_path), "--backend", "ray", "--workers", "2",
                              "--unit-roads", "1"])
    finally:
        stop.set()
        killer.join()
    assert killed, "no worker was killed during the run"
    assert _files(tmp_path) == serial_quick
    assert not ray.is_initialized()  # the Ray the command started is shut down


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_limit_rows_on_ray_write_the_serial_files(two_nodes: str, tmp_path: Path) -> None:
    """The limit's solves as Ray tasks on the cluster (fresh caches, 0.5 s of ISO road): the
    same result files."""
    pytest.importorskip("casadi", reason="the limit rows need CasADi (the optimal extra)")
    options = [*QUICK[:-1], "on", "--duration", "0.5", "--roads", "iso-C-72"]
    compare_policies.cli([*options, "--out", str(tmp_path / "serial"), "--limit-cache", str(tmp_path / "c1"),
                          "--workers", "1"])
    try:
        compare_policies.cli([*options, "--out", str(tmp_path / "ray"), "--limit-cache", str(tmp_path / "c2"),
                              "--backend", "ray", "--ray-address", two_nodes])
    finally:
        ray.shutdown()
    for name in (*COMPARED, "share_of_gap.csv"):
        assert (tmp_path / "serial" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes(), name
    assert (tmp_path / "ray" / "limit_run.json").is_file()


@pytest.mark.slow
@pytest.mark.xdist_group("ray-cluster")
def test_a_vehicle_suite_on_ray_writes_the_serial_files(two_nodes: str, tmp_path: Path) -> None:
    """The full car's quick suite, one unit per policy x road, on the cluster: byte for byte the
    serial run's files."""
    vehicle = ["--vehicle", "full", "--quick", "--duration", "1.5", "--no-progress"]
    compare_policies.cli([*vehicle, "--out", str(tmp_path / "serial")])
    try:
        compare_policies.cli([*vehicle, "--out", str(tmp_path / "ray"), "--backend", "ray", "--ray-address",
                              two_nodes, "--unit-roads", "1"])
    finally:
        ray.shutdown()
    assert _files(tmp_path / "ray") == _files(tmp_path / "serial")
