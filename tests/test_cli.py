"""The command line: exit codes, messages, the log it writes and what inspect reports."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from log_records import INSPECT_ROBOT_KEYS
from paths import PAPER
from typer.testing import CliRunner

from formcli.cli import app

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def assert_user_error(result, *fragments: str) -> None:
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    for fragment in fragments:
        assert fragment in result.output, result.output


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "paper.mcap"
    result = invoke("run", PAPER, "--out", out, "--steps", "80")
    assert result.exit_code == 0, result.output
    return out


def test_run_writes_a_log_and_prints_a_summary(paper_log):
    assert paper_log.exists()
    assert not list(paper_log.parent.glob(".*.partial"))


def test_inspect_json_has_the_documented_keys(paper_log):
    result = invoke("inspect", paper_log, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["scenario"] == "paper"
    assert summary["solver"] == "sdn"
    assert summary["steps"] == 80
    assert summary["dt"] == 0.05
    assert set(summary["robots"]) == {"leader", "follower1", "follower2"}
    for robot in summary["robots"].values():
        assert set(robot) >= INSPECT_ROBOT_KEYS
        for key in ("tau_r", "tau_l", "speed", "omega"):
            low, high = robot[key]
            assert low <= high
    assert summary["robots"]["leader"]["role"] == "leader"
    assert summary["robots"]["leader"]["final_distance_error_m"] is None
    assert summary["robots"]["follower1"]["leader"] == "leader"
    assert isinstance(summary["robots"]["follower1"]["final_distance_error_m"], float)
    stats = summary["solver_stats"]
    assert set(stats["solve_time_ms"]) == {"median", "p99", "max"}
    assert set(stats["iterations"]) == {"median", "max"}
    assert stats["not_converged"] == 0


def test_inspect_text_summary(paper_log):
    result = invoke("inspect", paper_log)
    assert result.exit_code == 0, result.output
    assert "follower1" in result.output and "not converged: 0" in result.output


def test_existing_log_is_not_overwritten_without_force(paper_log):
    before = paper_log.read_bytes()
    result = invoke("run", PAPER, "--out", paper_log, "--steps", "2")
    assert_user_error(result, "exists", "--force")
    assert paper_log.read_bytes() == before


def test_force_overwrites(tmp_path):
    out = tmp_path / "run.mcap"
    out.write_bytes(b"old")
    result = invoke("run", PAPER, "--out", out, "--steps", "3", "--force", "--solver", "osqp")
    assert result.exit_code == 0, result.output
    summary = json.loads(invoke("inspect", out, "--json").output)
    assert summary["steps"] == 3 and summary["solver"] == "osqp"


def test_missing_scenario_file(tmp_path):
    missing = tmp_path / "nope.yaml"
    assert_user_error(invoke("run", missing), str(missing), "does not exist")


def test_scenario_that_is_not_yaml(write_scenario):
    path = write_scenario("robots: [unclosed\n  - x: {")
    assert_user_error(invoke("run", path), str(path), "YAML")


def test_scenario_that_fails_validation_names_the_field(write_scenario, paper_data):
    paper_data["mpc"]["horizon"] = -3
    paper_data["robots"][1]["mass"] = "heavy"
    path = write_scenario(paper_data)
    result = invoke("run", path)
    assert_user_error(result, str(path), "mpc.horizon", "robots.1.mass")


def test_unknown_key_is_an_error(write_scenario, paper_data):
    paper_data["mpc"]["horizn"] = 5
    path = write_scenario(paper_data)
    assert_user_error(invoke("run", path), "mpc.horizn", "unknown key")


def test_unknown_solver(tmp_path):
    result = invoke("run", PAPER, "--solver", "nosuch", "--out", tmp_path / "x.mcap")
    assert_user_error(result, "nosuch", "sdn")
    assert not (tmp_path / "x.mcap").exists()


def test_inspect_missing_and_non_mcap_files(tmp_path):
    assert_user_error(invoke("inspect", tmp_path / "none.mcap"), "does not exist")
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap file")
    assert_user_error(invoke("inspect", junk), str(junk))


def test_schema_is_json_schema_of_the_scenario():
    result = invoke("schema")
    assert result.exit_code == 0
    schema = json.loads(result.output)
    assert schema["title"] == "Scenario"
    assert {"robots", "formation", "mpc", "simulation", "solver"} <= set(schema["properties"])
