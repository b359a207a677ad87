"""`formcli sweep` on a local Dask cluster: rows, abort rows, logs, existing DIR, resume."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
from cli_helpers import assert_user_error, invoke
from sweep_helpers import tight_torques, write_sweep

from formcli.sweep import RESULTS

COLUMNS = [
    "case",
    "mpc.horizon",
    "solver.options.max_iter",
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

# cases 1 and 3: an SDN of one iteration does not solve the first QP: the run aborts
BODY = {"grid": {"mpc.horizon": [10, 20], "solver.options.max_iter": [500, 1]}}


@pytest.fixture
def sweep_file(tmp_path):
    return write_sweep(tmp_path, BODY, mpc=tight_torques())


def test_sweep_writes_one_row_per_case_and_aborts_do_not_stop_it(tmp_path, sweep_file):
    out = tmp_path / "out"
    result = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--logs", "failed")
    assert result.exit_code == 0, result.output
    table = pq.read_table(out / RESULTS).sort_by("case")
    assert table.column_names == COLUMNS
    rows = table.to_pylist()
    assert [r["case"] for r in rows] == [0, 1, 2, 3]
    assert [r["status"] for r in rows] == ["completed", "aborted", "completed", "aborted"]
    assert [r["mpc.horizon"] for r in rows] == [10, 10, 20, 20]
    assert all("did not solve the QP" in r["message"] for r in rows[1::2])
    assert [r["formation_reached"] for r in rows] == [True, False, True, False]
    assert (out / "sweep.yaml").read_text() == sweep_file.read_text()
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["case-0001.mcap", "case-0003.mcap"]
    assert "completed" in result.output and "aborted" in result.output
    assert "formation reached: 2 of 2 completed cases (100.0 %)" in result.output
    assert "max_abs_torque" in result.output

    again = invoke("sweep", sweep_file, "--out", out, "--workers", "1")
    assert_user_error(again, "exists and is not empty", "--resume", "--force")
    assert pq.read_table(out / RESULTS).num_rows == 4  # not replaced

    other = write_sweep(tmp_path, {"grid": {"mpc.horizon": [10, 30]}}, file="other.yaml")
    refused = invoke("sweep", other, "--out", out, "--workers", "1", "--resume")
    assert_user_error(refused, "holds the results of another sweep")

    forced = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--force")
    assert forced.exit_code == 0, forced.output
    assert not (out / "logs").exists()
    assert pq.read_table(out / RESULTS).num_rows == 4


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


def test_resume_with_nothing_left_starts_no_cluster_and_fits_80_columns(tmp_path, monkeypatch):
    """Issue 23: `--resume` with every case done started a Dask cluster (4.6 s to print "ran
    0 cases"); at 80 columns the metric names were cut (solve_time_ms_m..., _p...)."""
    from sweep_helpers import finished_sweep

    import formcli.sweep.runner as runner

    sweep_file, out = finished_sweep(tmp_path)

    def no_cluster(*args, **kwargs):
        raise AssertionError("a cluster was started")

    monkeypatch.setattr(runner, "connect", no_cluster)
    result = invoke("sweep", sweep_file, "--out", out, "--resume", env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    assert "ran 0 cases: all 2 cases already done, no cluster started" in result.output
    lines = result.output.splitlines()
    assert max(len(line) for line in lines) <= 80
    assert "…" not in result.output  # no name cut
    rows = [line for line in lines if line.startswith("│ solve_time_ms_")]
    following = [lines[lines.index(row) + 1] for row in rows]
    assert ["median" in f for f in following] == [True, False]
    assert ["p99" in f for f in following] == [False, True]
