"""One sweep case run in-process: the figures of `formcli run`, abort and error rows."""

from __future__ import annotations

import math
import re

import pytest
import yaml
from sweep_helpers import direct_figures, tight_torques, write_sweep

from formcli.log.reader import read_log
from formcli.sweep.case import METRIC_COLUMNS, run_case
from formcli.sweep.spec import read_sweep

TIGHT = {"min": [-0.05, -0.05], "max": [0.05, 0.05]}  # N·m: binds at the start
REL = 1e-9  # same code, other process: equal up to this relative tolerance


def assert_matches_direct_run(row: dict, figures: dict) -> None:
    """The row's figures are those `formcli inspect` reads from `formcli run`'s log."""
    followers = [r for r in figures["robots"].values() if r["leader"] is not None]
    finals = [abs(r["final_distance_error_m"]) for r in followers]
    angles = [abs(r["final_angle_error_deg"]) for r in followers]
    torques = [abs(v) for r in figures["robots"].values() for v in (*r["tau_r"], *r["tau_l"])]
    assert row["max_abs_final_distance_error_m"] == pytest.approx(max(finals), rel=REL)
    assert row["max_abs_final_angle_error_deg"] == pytest.approx(max(angles), rel=REL, abs=1e-12)
    assert row["max_abs_torque"] == pytest.approx(max(torques), rel=REL)
    assert row["not_converged"] == figures["solver_stats"]["not_converged"]
    assert row["status"] == figures["status"]
    verdict = figures.get("formation")  # `inspect --json` has it once main's verdict is in
    if verdict is not None:
        assert row["formation_reached"] == verdict["reached"]
        settled = [v["settled_at_s"] for v in verdict["robots"].values()]
        expected = None if None in settled else max(settled)
        assert row["settle_time_s"] == pytest.approx(expected)
    safety = figures["safety"]
    assert row["safe"] == safety["safe"] and row["collisions"] == safety["collisions"]
    assert row["min_pair_distance_m"] == pytest.approx(safety["min_pair_distance_m"], rel=REL)
    assert row["min_obstacle_clearance_m"] == safety["min_obstacle_clearance_m"]  # None here
    assert row["limit_violations"] == sum(safety["limit_violations"].values())


def test_a_case_has_the_figures_of_formcli_run(tmp_path):
    sweep = read_sweep(
        write_sweep(tmp_path, {"grid": {"robots.follower1.initial_state.x": [-1.2, -0.6]}})
    )
    rows = []
    for case in sweep.cases:
        text = sweep.case_text(case)
        row = run_case(case.index, text)
        assert set(METRIC_COLUMNS) <= set(row) and row["log"] is None
        assert_matches_direct_run(row, direct_figures(tmp_path, text, f"case{case.index}"))
        rows.append(row)
    assert rows[0]["status"] == rows[1]["status"] == "completed"
    # a start 0.6 m behind the slot is a transient, not the base case's figures
    assert rows[0]["max_abs_torque"] > rows[1]["max_abs_torque"]
    # the base case starts in the slots; its transient peaks 2 % under the angle tolerance, so
    # "settled at 0.00 s" would be within rounding: it settles within 0.5 s, far from it
    assert rows[1]["formation_reached"] is True and rows[1]["settle_time_s"] <= 0.5
    assert rows[0]["settle_time_s"] > 0.0
    assert (
        rows[0]["wall_s"] > 0.0 and rows[0]["solve_time_ms_p99"] >= rows[0]["solve_time_ms_median"]
    )


def test_an_aborting_case_is_a_row_with_its_log_when_asked(tmp_path):
    body = {"grid": {"solver.options.max_iter": [1]}}
    sweep = read_sweep(write_sweep(tmp_path, body, mpc=tight_torques()))
    text = sweep.case_text(sweep.cases[0])
    row = run_case(0, text, logs="failed")
    assert row["status"] == "aborted"
    # (which robot stops first depends on the SDN: since its trial step solves the leader's
    # binding-torque QPs in one iteration, a follower's at step 3 is the first it cannot)
    assert re.search(r"^step \d+ \(t = .*\), robot '\w+': sdn did not solve the QP", row["message"])
    assert_matches_direct_run(row, direct_figures(tmp_path, text, "aborting"))
    log = tmp_path / "kept.mcap"
    log.write_bytes(row["log"])
    kept = read_log(log)
    assert kept.result is not None and kept.result.status == "aborted"
    assert run_case(0, text, logs="none")["log"] is None


def test_logs_all_keeps_the_log_of_a_completed_case(tmp_path, paper_data):
    paper_data["simulation"]["duration"] = 1.0  # as long as the paper's horizon (20 steps)
    row = run_case(7, paper_data, logs="all")
    assert row["status"] == "completed"
    log = tmp_path / "case.mcap"
    log.write_bytes(row["log"])
    kept = read_log(log)
    assert kept.steps == 20 and kept.result is not None and kept.result.status == "completed"
    assert "formation" in kept.result.extra


def test_a_case_that_raises_is_an_error_row():
    row = run_case(3, "robots: 3")
    assert row["status"] == "error"
    assert row["message"].startswith("ValidationError")
    assert row["formation_reached"] is None and math.isfinite(row["wall_s"])


def test_chunks_share_a_task_and_keep_every_case_apart():
    from formcli.sweep.case import run_cases
    from formcli.sweep.runner import MAX_CHUNK, chunk_size

    assert chunk_size(40, 2) == 2 and chunk_size(10_000, 400) == 3
    assert chunk_size(3, 2) == 1 and chunk_size(10**6, 1) == MAX_CHUNK
    good = {"robots": [{"name": "solo"}], "simulation": {"duration": 0.1}}
    bad = {"robots": [{"name": "solo", "mass": -1.0}]}  # an invalid case: its own error row
    rows = run_cases([7, 8], [good, bad])
    assert [r["status"] for r in rows] == ["completed", "error"]
    assert rows[0]["wall_s"] > 0 and rows[1]["message"]


def test_a_case_counts_the_qps_a_fallback_solved_as_not_converged(tmp_path):
    # 3 explicit-Euler steps fall short whenever a torque limit binds; OSQP then solves the
    # QP and its answer is the record: the row still counts the SDN's failure, as `inspect`
    text = yaml.safe_dump(
        {
            "name": "falls-short",
            "robots": [{"name": "solo", "initial_state": {"speed": 0.3}}],
            "leader_reference": {"type": "line", "speed": 1.0},
            "mpc": {"horizon": 10, "control_horizon": 2, "torque_limits": TIGHT},
            "simulation": {"dt": 0.05, "duration": 1.0},
            "solver": {
                "name": "sdn",
                "options": {"method": "euler", "max_iter": 3},
                "on_failure": {"fallback": "osqp"},
            },
        }
    )
    row = run_case(0, text)
    stats = direct_figures(tmp_path, text, "falls-short")["solver_stats"]
    assert row["not_converged"] == stats["not_converged"] == stats["policy_uses"]["fallback:osqp"]
    assert row["not_converged"] > 0
