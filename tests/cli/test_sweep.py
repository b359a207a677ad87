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
