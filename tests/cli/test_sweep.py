"""`formcli sweep` on a local Dask cluster: rows, abort rows, logs, existing DIR, resume."""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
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
    "safe",
    "collisions",
    "min_pair_distance_m",
    "min_obstacle_clearance_m",
    "limit_violations",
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


def _read_only_parent(tmp_path) -> Path:
    """A directory where files cannot be created: a folder without write permission, or for
    root (whom permissions do not stop) a read-only file system's folder."""
    import os
    import tempfile

    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    for candidate in (folder, Path("/sys/kernel"), Path("/proc/self")):
        try:
            with tempfile.NamedTemporaryFile(dir=candidate):
                pass
        except OSError:
            return candidate
    os.chmod(folder, 0o755)
    pytest.skip("no directory here refuses new files")


def test_an_out_dir_in_a_read_only_parent_is_refused_before_anything_runs(tmp_path, sweep_file):
    parent = _read_only_parent(tmp_path)
    out = parent / "results"
    result = invoke("sweep", sweep_file, "--out", out, "--workers", "1")
    assert_user_error(result, f"--out {out}: ", f"{parent}")
    assert "PermissionError" not in result.output and not out.exists()


# -- exactly once, never through a link, one sweep per DIR (issue 24) -----------------------

SMALL = {"grid": {"mpc.horizon": [10, 20]}}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A sweep file of 2 cases and a DIR holding its results with their logs."""
    folder = tmp_path_factory.mktemp("finished")
    sweep = write_sweep(folder, SMALL)
    out = folder / "out"
    result = invoke("sweep", sweep, "--out", out, "--workers", "1", "--logs", "all")
    assert result.exit_code == 0, result.output
    return sweep, out


def _copy(finished, tmp_path, cases: list[int] | None = None):
    """The finished sweep's file and DIR copied to ``tmp_path``; ``cases``: the rows kept
    (and repeated) in the copy's results, in order."""
    import shutil

    sweep, out = finished
    shutil.copy(sweep, tmp_path / sweep.name)
    shutil.copy(sweep.parent / "base.yaml", tmp_path / "base.yaml")
    copy = tmp_path / "out"
    shutil.copytree(out, copy, symlinks=True)
    if cases is not None:
        table = pq.read_table(out / RESULTS)
        rows = {r["case"]: r for r in table.to_pylist()}
        made = [dict(rows.get(c, rows[0]), case=c) for c in cases]
        pq.write_table(pa.Table.from_pylist(made, schema=table.schema), copy / RESULTS)
    return tmp_path / sweep.name, copy


def _snapshot(folder) -> dict:
    return {
        str(p.relative_to(folder)): (os.readlink(p) if p.is_symlink() else p.read_bytes())
        for p in sorted(folder.rglob("*"))
        if p.is_symlink() or p.is_file()
    }


@pytest.mark.parametrize(
    ("cases", "fragments"),
    [
        ([0, 0, 0, 1], ["1 case more than once", "0 (3 rows)"]),
        ([0, 1, 5, 999999], ["2 cases the sweep does not have", "5, 999999", "0 to 1"]),
    ],
)
def test_resume_refuses_rows_that_are_not_the_sweep_s_cases_once(
    tmp_path, finished, cases, fragments
):
    """``--resume`` on results holding case 0 three times, or cases 5 and 999999 that the
    sweep does not have: exit 2 naming them, nothing changed (it kept them, exit 0)."""
    sweep, out = _copy(finished, tmp_path, cases)
    before = _snapshot(out)
    result = invoke("sweep", sweep, "--out", out, "--workers", "1", "--resume")
    assert_user_error(result, str(out / RESULTS), "nothing was changed", *fragments)
    assert _snapshot(out) == before


def test_resume_refuses_results_without_the_safety_columns(tmp_path, finished):
    """Results of a formcli before the safety verdict's columns: ``--resume`` could not cast
    its rows to the new schema (a traceback); exit 2 naming the columns, nothing changed."""
    sweep, out = _copy(finished, tmp_path)
    table = pq.read_table(out / RESULTS)
    pq.write_table(table.drop_columns(["safe", "limit_violations"]), out / RESULTS)
    before = _snapshot(out)
    result = invoke("sweep", sweep, "--out", out, "--workers", "1", "--resume")
    assert_user_error(result, str(out / RESULTS), "safe, limit_violations", "--force")
    assert _snapshot(out) == before


@pytest.mark.parametrize("dangling", [False, True])
@pytest.mark.parametrize("name", ["sweep.yaml", ".results.parquet.partial", "logs"])
def test_resume_never_writes_through_a_link(tmp_path, finished, name, dangling):
    """``--resume`` with ``DIR/sweep.yaml``, ``DIR/.results.parquet.partial`` or
    ``DIR/logs`` a link (to a file or directory outside DIR, or dangling): the victims were
    overwritten. Now a link at a target is exit 2 before anything runs, nothing changed; a
    partial file is a killed sweep's, which --resume replaces as ``run --force`` does: the
    link itself, never its target."""
    sweep, out = _copy(finished, tmp_path, [0])
    victim = tmp_path / "victim"
    if name == "logs":
        import shutil

        shutil.rmtree(out / "logs")
        if not dangling:
            victim.mkdir()
            (victim / "mine.txt").write_text("mine")
    else:
        (out / name).unlink(missing_ok=True)
        if not dangling:
            victim.write_text("precious")
    (out / name).symlink_to(victim)
    before, outside = _snapshot(out), _snapshot(victim) if victim.is_dir() else {}
    args = ("sweep", sweep, "--out", out, "--workers", "1", "--logs", "all", "--resume")
    result = invoke(*args)
    if name.endswith(".partial"):
        assert result.exit_code == 0, result.output
        assert not os.path.lexists(out / name)
        assert sorted(pq.read_table(out / RESULTS).column("case").to_pylist()) == [0, 1]
    else:
        assert_user_error(result, "symbolic link", name)
        assert _snapshot(out) == before
    if dangling:
        assert not os.path.lexists(victim)
    elif victim.is_dir():
        assert _snapshot(victim) == outside
    else:
        assert victim.read_text() == "precious"


def test_a_case_log_link_is_never_written_through(tmp_path, finished):
    """``DIR/logs/case-0001.mcap`` a link: refused before anything runs (``--resume``);
    with ``--force`` the logs directory is replaced whole, the link's target untouched."""
    sweep, out = _copy(finished, tmp_path, [0])
    victim = tmp_path / "victim.mcap"
    victim.write_bytes(b"precious")
    (out / "logs" / "case-0001.mcap").unlink()
    (out / "logs" / "case-0001.mcap").symlink_to(victim)
    args = ("sweep", sweep, "--out", out, "--workers", "1", "--logs", "all")
    assert_user_error(invoke(*args, "--resume"), "symbolic links", "case-0001.mcap")
    result = invoke(*args, "--force")
    assert result.exit_code == 0, result.output
    assert victim.read_bytes() == b"precious"
    assert not (out / "logs" / "case-0001.mcap").is_symlink()
    assert sorted(pq.read_table(out / RESULTS).column("case").to_pylist()) == [0, 1]


def test_force_with_the_logs_directory_a_link_is_refused_cleanly(tmp_path, finished):
    """``--force`` with ``DIR/logs`` a link: ``OSError: Cannot call rmtree on a symbolic
    link``; now exit 2 naming it (a link is never written through, even with --force)."""
    import shutil

    sweep, out = _copy(finished, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    shutil.move(out / "logs", elsewhere)
    (out / "logs").symlink_to(elsewhere)
    before = _snapshot(elsewhere)
    result = invoke("sweep", sweep, "--out", out, "--workers", "1", "--force")
    assert_user_error(result, "symbolic link", str(out / "logs"))
    assert _snapshot(elsewhere) == before and (out / "logs").is_symlink()
