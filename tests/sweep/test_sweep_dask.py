"""Sweeps on real Dask clusters give the runs.csv of the synchronous scheduler, byte for byte:
a `distributed.LocalCluster` of two worker processes, and a `dask scheduler` with a `dask worker`
started as processes on 127.0.0.1."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import dask
import numpy as np
import pytest
from distributed import Client, LocalCluster

from arcgen.cli import main
from arcgen.sweep.execute import Executor

MODEL = Path(__file__).resolve().parents[2] / "examples" / "swing_arm.yaml"
DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT = 60.0


def write_short_csv(path: Path) -> Path:
    """A 0.2 s move of 10 mm (columns t, x)."""
    t = np.arange(201) * 1e-3
    x = 0.005 * (1.0 - np.cos(np.pi * t / t[-1]))
    path.write_text("t,x\n" + "".join(f"{a:.3f},{b:.9f}\n" for a, b in zip(t, x)), encoding="utf-8")
    return path


def sweep_args(csv_path: Path, out: Path, scheduler: str) -> list[str]:
    return ["sweep", str(MODEL), "--trajectory", str(csv_path), "--draws", "5", "--seed", "3",
            "--vary", "m=uniform(1500,5000)", "--vary", "valve_hz=uniform(8,25)", "--vary", "Fc=loguniform(50,500)",
            "--vary", "Ps=uniform(5e6,8e6)", "--controllers", "ARC,DRC", "--batch-size", "2",
            "--scheduler", scheduler, "--out", str(out), "--quiet"]


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_short_csv(tmp_path_factory.mktemp("traj") / "short.csv")


@pytest.fixture(scope="module")
def synchronous_csv(short_csv: Path, tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("sync") / "out"
    assert main(sweep_args(short_csv, out, "synchronous")) == 0
    return (out / "runs.csv").read_bytes()


@pytest.fixture(scope="module")
def local_client() -> Iterator[Client]:
    with warnings.catch_warnings():  # "port 8787 in use": the scheduler's health routes move to a free port
        warnings.simplefilter("ignore", UserWarning)
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        yield client


def test_a_local_cluster_gives_the_runs_of_the_synchronous_scheduler(
        local_client: Client, short_csv: Path, synchronous_csv: bytes, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(sweep_args(short_csv, out, local_client.scheduler.address)) == 0
    assert (out / "runs.csv").read_bytes() == synchronous_csv
    assert len(local_client.scheduler_info(n_workers=-1)["workers"]) == 2


def test_an_executor_on_a_client_runs_tasks_on_its_workers_in_order(local_client: Client) -> None:
    with Executor(local_client, progress=False) as executor:
        assert executor.n_workers == 2
        assert executor.map(abs, [-3, 2, -1], "test") == [3, 2, 1]
    assert local_client.status == "running"  # a client the caller owns stays open


def test_the_processes_scheduler_gives_the_runs_of_the_synchronous_scheduler(
        short_csv: Path, synchronous_csv: bytes, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(sweep_args(short_csv, out, "processes") + ["--workers", "2"]) == 0
    assert (out / "runs.csv").read_bytes() == synchronous_csv


def _stop(process: subprocess.Popen) -> None:
    """End a process started here and its children, by its process group id."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """`dask scheduler` and one `dask worker` on 127.0.0.1; yields the scheduler's address."""
    scheduler_file = tmp_path / "scheduler.json"
    logs = tmp_path / "logs.txt"
    started: list[subprocess.Popen] = []
    try:
        with logs.open("w") as log:
            started.append(subprocess.Popen(
                [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(scheduler_file)], stdout=log, stderr=log, start_new_session=True))
            deadline = time.monotonic() + START_TIMEOUT
            while not scheduler_file.exists() and time.monotonic() < deadline:
                assert started[0].poll() is None, logs.read_text()
                time.sleep(0.1)
            address = json.loads(scheduler_file.read_text())["address"]
            started.append(subprocess.Popen(
                [str(DASK), "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                 "--host", "127.0.0.1"], stdout=log, stderr=log, start_new_session=True))
            with Client(address, timeout="20s") as client:
                client.wait_for_workers(1, timeout=START_TIMEOUT)
        yield address
    finally:
        for process in reversed(started):
            _stop(process)


def test_a_dask_scheduler_and_worker_give_the_runs_of_the_synchronous_scheduler(
        dask_cluster: str, short_csv: Path, synchronous_csv: bytes, tmp_path: Path) -> None:
    assert dask_cluster.startswith("tcp://127.0.0.1:")
    out = tmp_path / "out"
    assert main(sweep_args(short_csv, out, dask_cluster)) == 0
    assert (out / "runs.csv").read_bytes() == synchronous_csv
    assert "Dask cluster tcp://127.0.0.1" in (out / "report.md").read_text()


def test_an_unreachable_scheduler_is_one_line_and_writes_nothing(
        short_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    args = sweep_args(short_csv, out, "tcp://127.0.0.1:9")
    args[args.index("--controllers") + 1] = "ARC"
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        code = main(args)
    err = capsys.readouterr().err
    assert code != 0 and len(err.strip().splitlines()) == 1 and "cannot reach the Dask scheduler" in err
    assert not out.exists()


def _fail(task: int) -> int:
    raise ValueError(f"bad task {task}\nsecond line")


def test_a_failing_batch_is_one_line_naming_its_error(local_client: Client) -> None:
    from arcgen.sweep.execute import BatchError

    with Executor(local_client, progress=False) as executor, pytest.raises(BatchError, match=r"ValueError: bad task"):
        executor.map(_fail, [1], "test")
    with Executor("synchronous", progress=False) as executor, pytest.raises(BatchError, match=r"^a batch failed"):
        executor.map(_fail, [2], "test")


def test_the_local_cluster_runs_with_its_diagnostics_turned_down_and_restores_the_config() -> None:
    from arcgen.sweep.execute import LOCAL_CONFIG

    before = {key: dask.config.get(key) for key in LOCAL_CONFIG}
    with Executor("local", progress=False, workers=1) as executor:
        assert {key: dask.config.get(key) for key in LOCAL_CONFIG} == LOCAL_CONFIG
        assert executor.map(abs, [-1, 2, -3], "test") == [1, 2, 3]
    assert {key: dask.config.get(key) for key in LOCAL_CONFIG} == before

