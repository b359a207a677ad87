"""A sweep through an external Dask cluster: a `dask scheduler` and a `dask worker` started
as separate processes on 127.0.0.1 (random free ports), stopped by the test.

The grid varies a follower's start and the horizon of the paper scenario; each row must have
the figures of `formcli run` on the same case's scenario.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_helpers import invoke
from sweep_helpers import direct_figures, write_sweep

from formcli.sweep import RESULTS
from formcli.sweep.spec import read_sweep

from .test_case import assert_matches_direct_run

START_TIMEOUT_S = 60.0  # for the scheduler file and the worker to appear
STOP_TIMEOUT_S = 10.0


def _dask_cli() -> list[str]:
    script = Path(sys.executable).with_name("dask")
    if script.exists():
        return [str(script)]
    found = shutil.which("dask")
    if found is None:
        pytest.fail("the `dask` command (package dask/distributed) is not installed")
    return [found]


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(STOP_TIMEOUT_S)


def _wait_for_file(path: Path, processes: list[subprocess.Popen]) -> dict:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        for p in processes:
            assert p.poll() is None, f"{p.args} exited early with {p.returncode}"
        if path.exists():
            try:
                return json.loads(path.read_text())
            except json.JSONDecodeError:
                pass  # being written
        time.sleep(0.1)
    pytest.fail(f"the scheduler did not write {path} within {START_TIMEOUT_S:g} s")


@pytest.fixture
def cluster(tmp_path):
    """``tcp://127.0.0.1:PORT`` of a scheduler with one worker process (one thread)."""
    dask = _dask_cli()
    scheduler_file = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    common = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    processes = []
    try:
        processes.append(
            subprocess.Popen(
                [
                    *dask,
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(scheduler_file),
                ],
                **common,
            )
        )
        address = _wait_for_file(scheduler_file, processes)["address"]
        assert address.startswith("tcp://127.0.0.1:")
        processes.append(
            subprocess.Popen(
                [
                    *dask,
                    "worker",
                    address,
                    "--host",
                    "127.0.0.1",
                    "--nworkers",
                    "1",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--death-timeout",
                    "60",
                ],
                **common,
            )
        )
        yield address
    finally:
        for process in reversed(processes):
            _stop(process)


def test_a_grid_sweep_through_an_external_scheduler_matches_direct_runs(tmp_path, cluster):
    body = {
        "grid": {
            "robots.follower1.initial_state.x": [-1.2, -0.6],
            "mpc.horizon": [10, 20],
        }
    }
    sweep_file = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    result = invoke("sweep", sweep_file, "--out", out, "--scheduler", cluster)
    assert result.exit_code == 0, result.output
    assert "on 1 worker;" in result.output
    rows = pq.read_table(out / RESULTS).sort_by("case").to_pylist()
    sweep = read_sweep(sweep_file)
    assert len(rows) == len(sweep.cases) == 4
    for row, case in zip(rows, sweep.cases, strict=True):
        assert row["case"] == case.index
        assert (
            row["robots.follower1.initial_state.x"]
            == case.values["robots.follower1.initial_state.x"]
        )
        assert row["mpc.horizon"] == case.values["mpc.horizon"]
        figures = direct_figures(tmp_path, sweep.case_text(case), f"direct{case.index}")
        assert_matches_direct_run(row, figures)
    assert len({row["max_abs_torque"] for row in rows}) == 4  # four different runs


def test_an_unreachable_scheduler_is_a_user_error(tmp_path):
    import socket

    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sweep_file = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10]}})
    result = invoke(
        "sweep", sweep_file, "--out", tmp_path / "out", "--scheduler", f"tcp://127.0.0.1:{port}"
    )
    assert result.exit_code == 2, result.output
    assert "cannot connect" in result.output
    assert not (tmp_path / "out").exists()
