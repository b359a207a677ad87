"""Ctrl-C during `formcli sweep`: the finished rows are kept and --resume runs the rest."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest
import yaml
from cli_helpers import invoke
from paths import PAPER

from formcli.sweep import RESULTS

START_TIMEOUT_S = 60.0
#: 120 cases of the paper scenario: minutes on one worker, so that every signal comes while
#: cases still run.
GRID = {
    "mpc.horizon": [15, 20, 25, 30, 35],
    "robots.follower1.initial_state.x": [-0.9, -0.8, -0.7, -0.6, -0.5, -0.4],
    "robots.follower2.initial_state.x": [-0.6, -0.5, -0.4, -0.3],
}
CASES = 120


def test_ctrl_c_keeps_the_finished_rows(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: exit 130, the finished
    rows in results.parquet, and --resume runs the rest."""
    # cut to the paper's first 2 s (40 steps): about 10 s for the 120 cases on a quiet
    # machine, so that the signal 1.5 s after the start still comes while cases run, and
    # --resume's rest is short
    process, sweep_file, out = _sweep_process(tmp_path, duration_s=2.0)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (out / "sweep.yaml").exists():  # written once the cluster is up
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the sweep did not start in time"
            time.sleep(0.05)
        time.sleep(1.5)
        os.killpg(process.pid, signal.SIGINT)
    finally:
        err = _end(process, timeout=60)
    assert process.returncode == 130, err
    assert "--resume` runs the rest" in err and "Traceback" not in err
    rows = pq.read_table(out / RESULTS).to_pylist()
    assert len(rows) < CASES
    assert all(r["status"] == "completed" for r in rows)  # no case lost to the signal is a row
    resumed = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert sorted(pq.read_table(out / RESULTS).column("case").to_pylist()) == list(range(CASES))


def _sweep_process(
    tmp_path, *extra: str, duration_s: float | None = None
) -> tuple[subprocess.Popen, object, object]:
    """``formcli sweep`` of the :data:`GRID`'s 120 cases (one worker) in a session of its own,
    each run for ``duration_s`` (s; the paper's own 20 s by default); returns the process,
    the sweep file and DIR."""
    grid = GRID if duration_s is None else {**GRID, "simulation.duration": [duration_s]}
    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(yaml.safe_dump({"scenario": str(PAPER), "grid": grid}))
    out = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "formcli.cli.main", "sweep", str(sweep_file), "--out", str(out)]
        + ["--workers", "1", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        text=True,
    )
    return process, sweep_file, out


def _children(pid: int) -> list[tuple[int, int, str]]:
    """Every process below ``pid``: (pid, parent pid, command line)."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                parent = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                command = f.read().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        table[int(entry)] = (parent, command)
    below, todo = [], [pid]
    while todo:
        top = todo.pop()
        for child, (parent, command) in table.items():
            if parent == top:
                below.append((child, parent, command))
                todo.append(child)
    return below


def _a_worker_runs(pid: int) -> bool:
    """A Dask worker process of the sweep ``pid`` exists (not multiprocessing's resource
    tracker or fork server)."""
    for _, parent, command in _children(pid):
        if "resource_tracker" in command or ("forkserver" in command and parent == pid):
            continue
        return True
    return False


def _end(process: subprocess.Popen, timeout: float = 90.0) -> str:
    try:
        return process.communicate(timeout=timeout)[1]
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def test_ctrl_c_while_the_workers_start_is_never_lost(tmp_path):
    """Issue 24: a Ctrl-C (SIGINT to the process group) as the cluster's worker starts was
    ignored with the workers' SIGINT (they must not see it) and the sweep ran every case and
    exited 0. Now: exit 130, the rows so far (none or some), no traceback."""
    if not os.path.isdir("/proc"):
        pytest.skip("needs /proc to see the worker processes")
    process, _, out = _sweep_process(tmp_path)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not _a_worker_runs(process.pid):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no worker started in time"
            time.sleep(0.02)
        os.killpg(process.pid, signal.SIGINT)
    finally:
        err = _end(process)
    assert process.returncode == 130, err
    assert "stopped by SIGINT" in err and "Traceback" not in err, err
    if (out / RESULTS).exists():
        assert pq.read_table(out / RESULTS).num_rows < CASES


def test_a_second_sweep_on_a_dir_being_written_is_refused(tmp_path):
    """Issue 24: two ``formcli sweep`` on one ``--out`` at once left the first's
    results.parquet unreadable and the second died with ``FileNotFoundError``. Now the
    second refuses with exit 2 (with or without ``--force``) while the first holds DIR's
    lock, and the first's results are whole."""
    process, sweep_file, out = _sweep_process(tmp_path)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (out / "sweep.yaml").exists():  # written under DIR's lock
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the sweep did not start in time"
            time.sleep(0.05)
        for extra in ((), ("--force",), ("--resume",)):
            second = invoke("sweep", sweep_file, "--out", out, "--workers", "1", *extra)
            assert second.exit_code == 2, second.output
            assert "another formcli sweep is writing this directory" in second.output
        os.killpg(process.pid, signal.SIGINT)
    finally:
        err = _end(process)
    assert process.returncode == 130, err
    rows = pq.read_table(out / RESULTS).to_pylist()  # readable: written by the first alone
    assert len(rows) < CASES and all(r["status"] == "completed" for r in rows)
