"""`formcli sweep` on a local Dask cluster: rows, abort rows, logs, existing DIR, resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest
import yaml
from cli_helpers import assert_user_error, invoke
from paths import PAPER
from sweep_helpers import write_sweep

from formcli.sweep.layout import RESULTS
from formcli.sweep.runner import connect, run_sweep
from formcli.sweep.spec import read_sweep

COLUMNS = [
    "case",
    "robots.follower1.mass",
    "mpc.horizon",
    "seed",
    "status",
    "message",
    "formation_reached",
    "max_abs_final_distance_error_m",
    "max_abs_final_angle_error_deg",
    "settle_time_s",
    "max_abs_torque",
    "solve_time_ms_median",
    "solve_time_ms_p99",
    "not_converged",
    "wall_s",
]

# case 1 and 3: a follower of 1e-8 kg makes its QP not strictly convex: the run aborts
BODY = {"grid": {"robots.follower1.mass": [2.0, 1e-8], "mpc.horizon": [10, 20]}}


@pytest.fixture
def sweep_file(tmp_path):
    return write_sweep(tmp_path, BODY)


def test_sweep_writes_one_row_per_case_and_aborts_do_not_stop_it(tmp_path, sweep_file):
    out = tmp_path / "out"
    result = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--logs", "failed")
    assert result.exit_code == 0, result.output
    table = pq.read_table(out / RESULTS).sort_by("case")
    assert table.column_names == COLUMNS
    rows = table.to_pylist()
    assert [r["case"] for r in rows] == [0, 1, 2, 3]
    assert [r["status"] for r in rows] == ["completed", "completed", "aborted", "aborted"]
    assert [r["mpc.horizon"] for r in rows] == [10, 20, 10, 20]
    assert all("did not solve the QP" in r["message"] for r in rows[2:])
    assert all(r["formation_reached"] for r in rows[:2])
    assert (out / "sweep.yaml").read_text() == sweep_file.read_text()
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["case-0002.mcap", "case-0003.mcap"]
    assert "completed" in result.output and "aborted" in result.output
    assert "formation reached: 2 of 2 completed cases (100.0 %)" in result.output
    assert "max_abs_torque" in result.output

    again = invoke("sweep", sweep_file, "--out", out, "--workers", "1")
    assert_user_error(again, "exists and is not empty", "--resume", "--force")
    assert pq.read_table(out / RESULTS).num_rows == 4  # not replaced

    forced = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--force")
    assert forced.exit_code == 0, forced.output
    assert not (out / "logs").exists()
    assert pq.read_table(out / RESULTS).num_rows == 4


def test_a_stopped_sweep_keeps_its_rows_and_resume_runs_the_rest(tmp_path, sweep_file):
    out = tmp_path / "out"
    out.mkdir()
    sweep = read_sweep(sweep_file)
    seen: list[dict] = []
    with connect(None, 1) as client:
        outcome = run_sweep(
            client, sweep, out, [0, 1, 2, 3], stopped=lambda: len(seen) >= 1, on_row=seen.append
        )
    assert outcome.interrupted
    kept = pq.read_table(out / RESULTS).column("case").to_pylist()
    assert 1 <= len(kept) < 4 and len(kept) == outcome.ran

    resumed = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert f"({len(kept)} already done)" in resumed.output
    cases = pq.read_table(out / RESULTS).column("case").to_pylist()
    assert sorted(cases) == [0, 1, 2, 3]

    other = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10, 30]}})
    refused = invoke("sweep", other, "--out", out, "--workers", "1", "--resume")
    assert_user_error(refused, "holds the results of another sweep")


def test_bad_options_are_refused_before_anything_runs(tmp_path, sweep_file):
    out = tmp_path / "out"
    assert_user_error(invoke("sweep", sweep_file, "--out", out, "--logs", "some"), "--logs some")
    assert_user_error(
        invoke("sweep", sweep_file, "--out", out, "--resume", "--force"), "give one of the two"
    )
    assert_user_error(
        invoke(
            "sweep", sweep_file, "--out", out, "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"
        ),
        "--workers sets the size of the local cluster",
    )
    assert not out.exists()
    (tmp_path / "file").write_text("x")
    assert_user_error(invoke("sweep", sweep_file, "--out", tmp_path / "file"), "is a file")


def test_ctrl_c_keeps_the_finished_rows(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: exit 130, the finished
    rows in results.parquet, and --resume runs the rest."""
    grid = {
        "mpc.horizon": [15, 20, 25, 30, 35],
        "robots.follower1.initial_state.x": [-0.9, -0.8, -0.7, -0.6, -0.5, -0.4],
    }
    sweep_file = tmp_path / "sweep.yaml"  # 30 cases of the whole paper run
    sweep_file.write_text(yaml.safe_dump({"scenario": str(PAPER), "grid": grid}))
    out = tmp_path / "out"
    formcli = [sys.executable, "-m", "formcli.cli"]
    process = subprocess.Popen(
        [*formcli, "sweep", str(sweep_file), "--out", str(out), "--workers", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "sweep.yaml").exists():  # written once the cluster is up
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the sweep did not start within 60 s"
            time.sleep(0.05)
        time.sleep(1.5)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 130, err
    assert "--resume` runs the rest" in err and "Traceback" not in err
    rows = pq.read_table(out / RESULTS).to_pylist()
    assert len(rows) < 30
    assert all(r["status"] == "completed" for r in rows)  # no case lost to the signal is a row
    resumed = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert sorted(pq.read_table(out / RESULTS).column("case").to_pylist()) == list(range(30))
