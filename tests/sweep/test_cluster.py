"""A sweep through an external Dask cluster: a `dask scheduler` and a `dask worker` started
as separate processes on 127.0.0.1 (random free ports), stopped by the test.

The grid varies a follower's start and the horizon of the paper scenario; each row must have
the figures of `formcli run` on the same case's scenario.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_helpers import assert_user_error, invoke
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


# ----------------------------------------------- schedulers that are not (issue 24)


def _sweep_in_thread(args: list, limit_s: float):
    """``invoke(*args)`` in a thread; its result, or None when it did not end in ``limit_s``
    (a hang must fail the test, not the suite)."""
    import threading

    results = []
    thread = threading.Thread(target=lambda: results.append(invoke(*args)), daemon=True)
    thread.start()
    thread.join(limit_s)
    return results[0] if results else None


def test_a_scheduler_port_that_never_answers_is_an_error_in_bounded_time(tmp_path, monkeypatch):
    import socket

    from formcli.sweep import runner

    monkeypatch.setattr(runner, "SCHEDULER_ANSWER_S", 2.0)
    sweep_file = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10]}})
    with socket.socket() as silent:  # the kernel accepts connections; nobody answers
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        port = silent.getsockname()[1]
        out = tmp_path / "out"
        result = _sweep_in_thread(
            ["sweep", sweep_file, "--out", out, "--scheduler", f"tcp://127.0.0.1:{port}"], 60
        )
    assert result is not None, "the sweep still waited after 60 s"
    assert_user_error(result, f"tcp://127.0.0.1:{port}: no answer within 2 s")
    assert not out.exists()


def test_a_scheduler_address_of_an_http_server_is_an_error(tmp_path):
    import socket
    import threading

    def answer_http(server: socket.socket) -> None:
        # what a web server says to bytes that are not HTTP, at once
        with contextlib.suppress(OSError):
            while True:
                conn, _ = server.accept()
                with conn:
                    conn.recv(65536)
                    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")

    sweep_file = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10]}})
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        threading.Thread(target=answer_http, args=(server,), daemon=True).start()
        port = server.getsockname()[1]
        out = tmp_path / "out"
        result = _sweep_in_thread(
            ["sweep", sweep_file, "--out", out, "--scheduler", f"127.0.0.1:{port}"], 60
        )
    assert result is not None, "the sweep still waited after 60 s"
    assert_user_error(result, "is not a Dask scheduler")
    assert "MemoryError" not in result.output and not out.exists()


@pytest.mark.parametrize(
    "address", ["ucx://127.0.0.1:8786", "tls://127.0.0.1:8786", "inproc://x", "ws://h:1"]
)
def test_unsupported_scheduler_protocols_are_refused_by_name(tmp_path, address):
    sweep_file = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10]}})
    out = tmp_path / "out"
    result = invoke("sweep", sweep_file, "--out", out, "--scheduler", address)
    scheme = address.split("://")[0]
    assert_user_error(result, f"the protocol {scheme}:// is not supported", "tcp://HOST:PORT")
    assert not out.exists()


def test_more_workers_than_cores_needs_oversubscribe(tmp_path, monkeypatch):
    from formcli.terminal import warmup

    monkeypatch.setattr(warmup, "usable_cores", lambda: 2)
    sweep_file = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10]}})
    out = tmp_path / "out"
    result = invoke("sweep", sweep_file, "--out", out, "--workers", "1000")
    assert_user_error(result, "--workers 1000: this machine has 2 cores", "--oversubscribe")
    assert not out.exists()
