"""The command line: exit codes, messages, the log it writes and what inspect reports."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, invoke
from log_records import INSPECT_ROBOT_KEYS
from paths import PAPER, SCENARIOS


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


# ------------------------------------------------------------------ validate, output paths


def test_validate_ok_is_one_line():
    result = invoke("validate", PAPER)
    assert result.exit_code == 0, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"OK: {PAPER}: scenario 'paper'")
    assert "400 steps of 0.05 s" in lines[0] and "on_failure abort" in lines[0]


def test_counts_of_one_are_singular(write_scenario, tmp_path):
    """'1 robot', '1 step', '1 QP', '1 iteration': not '1 robots' (validate, run, abort)."""
    one = {
        "name": "one",
        "robots": [{"name": "solo", "initial_state": {"speed": 0.5}}],
        "leader_reference": {"type": "line", "speed": 1.0},
        "simulation": {"dt": 0.05, "duration": 0.05},
    }
    result = invoke("validate", write_scenario(one))
    assert result.exit_code == 0, result.output
    assert "'one', 1 robot (root leader 'solo'), 1 step of 0.05 s" in result.output
    # OSQP stopped after one iteration answers solved_inaccurate: one QP not solved
    one["solver"] = {"name": "osqp", "options": {"max_iter": 1}}
    one["simulation"]["duration"] = 0.5
    run = invoke("run", write_scenario(one, "abort.yaml"), "--out", tmp_path / "a.mcap")
    assert run.exit_code == 3, run.output
    text = " ".join(run.output.split())  # (rich wraps long lines)
    assert "after 1 iteration)" in text and "1 iterations" not in text
    assert "1 QP not solved by osqp" in text
    assert re.search(r"one / osqp: \d+ steps?\b", text)
    assert "1 steps" not in text and "1 robots" not in text and "1 QPs" not in text


def test_validate_reports_every_problem_with_its_line(write_scenario):
    text = (
        PAPER.read_text()
        .replace("mass: 2.0 ", "mass: -2.0 ")
        .replace("control_horizon: 3", "control_horizon: 30")
    )
    path = write_scenario(text)
    result = invoke("validate", path)
    assert_user_error(result, "2 problems", f"{path}:")
    lines = text.splitlines()
    mass_line = next(i + 1 for i, t in enumerate(lines) if "mass: -2.0" in t)
    nu_line = next(i + 1 for i, t in enumerate(lines) if "control_horizon: 30" in t)
    assert f"{path}:{mass_line}:5: robots.0.mass:" in result.output
    assert f"{path}:{nu_line}:3: mpc.control_horizon:" in result.output


def test_validate_checks_solver_names_and_options(write_scenario):
    text = re.sub(r"\n  on_failure:[^\n]*", "", PAPER.read_text())  # each case sets its own
    path = write_scenario(text.replace("name: sdn", "name: nosuch"))
    assert_user_error(invoke("validate", path), "solver.name:", "unknown solver 'nosuch'")
    path = write_scenario(text.replace("name: sdn", "name: sdn\n  options: {method: magic}"))
    result = invoke("validate", path)
    assert_user_error(result, "solver.options:", "rejects these options", "magic")
    assert f"{path}:" in result.output
    bad = "name: sdn\n  on_failure: {fallback: osqp, options: {no_such_setting: 1}}"
    path = write_scenario(text.replace("name: sdn", bad))
    result = invoke("validate", path)
    assert_user_error(result, "solver.on_failure.options:", "no_such_setting")
    path = write_scenario(text.replace("name: sdn", "name: sdn\n  on_failure: {fallback: nope}"))
    assert_user_error(invoke("validate", path), "solver.on_failure.fallback:", "'nope'")


def test_run_names_the_solver_field_of_the_file(tmp_path, write_scenario):
    path = write_scenario(PAPER.read_text().replace("name: sdn", "name: sdn\n  options: {atol: x}"))
    result = invoke("run", path, "--out", tmp_path / "x.mcap", "--steps", "2")
    assert_user_error(result, "solver.options:", f"{path}:")
    assert not list(tmp_path.glob("*.mcap")) and not list(tmp_path.glob(".*.partial"))


def test_missing_output_directory_is_an_error_and_not_created(tmp_path):
    out = tmp_path / "no" / "such" / "run.mcap"
    result = invoke("run", PAPER, "--out", out, "--steps", "2")
    assert_user_error(result, "does not exist", "create it first")
    assert not (tmp_path / "no").exists()


def test_output_that_is_a_directory(tmp_path):
    assert_user_error(invoke("run", PAPER, "--out", tmp_path, "--steps", "2"), "is a directory")


def test_output_in_a_file_instead_of_a_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = invoke("run", PAPER, "--out", blocker / "run.mcap", "--steps", "2")
    assert_user_error(result, "is not a directory")


def test_output_that_is_the_scenario(tmp_path, write_scenario):
    path = write_scenario(PAPER.read_text())
    before = path.read_text()
    result = invoke("run", path, "--out", path, "--steps", "2", "--force")
    assert_user_error(result, "is the scenario file itself")
    assert path.read_text() == before


def test_unfinished_log_is_not_replaced_without_force(tmp_path):
    out = tmp_path / "run.mcap"
    partial = tmp_path / ".run.mcap.partial"
    partial.write_bytes(b"left by a killed run")
    assert_user_error(invoke("run", PAPER, "--out", out, "--steps", "2"), "unfinished log")
    assert partial.read_bytes() == b"left by a killed run"
    result = invoke("run", PAPER, "--out", out, "--steps", "2", "--force")
    assert result.exit_code == 0, result.output
    assert out.exists() and not partial.exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_output_directory_not_writable(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        result = invoke("run", PAPER, "--out", locked / "run.mcap", "--steps", "2")
        assert_user_error(result, "not writable")
    finally:
        locked.chmod(0o700)


def test_unknown_solver_on_the_command_line(tmp_path):
    result = invoke("run", PAPER, "--solver", "nosuch", "--out", tmp_path / "x.mcap")
    assert_user_error(result, "--solver nosuch", "registered solvers")


def test_output_directory_not_writable_by_this_user(tmp_path, monkeypatch):
    import formcli.terminal.console as console

    access = os.access
    monkeypatch.setattr(
        console.os, "access", lambda p, mode: not mode & os.W_OK and access(p, mode)
    )
    result = invoke("run", PAPER, "--out", tmp_path / "run.mcap", "--steps", "2")
    assert_user_error(result, "not writable")
    assert not list(tmp_path.iterdir())


def test_unknown_solver_is_reported_with_the_other_problems(write_scenario):
    text = PAPER.read_text().replace("name: sdn", "name: sdm").replace("horizon: 20", "horizn: 20")
    path = write_scenario(text)
    result = invoke("validate", path)
    assert_user_error(result, "2 problems", "solver.name:", "unknown solver 'sdm'", "mpc.horizn:")


def test_steps_beyond_the_scenarios_duration_is_an_error(tmp_path):
    out = tmp_path / "x.mcap"
    result = invoke("run", PAPER, "--steps", "401", "--out", out)
    assert_user_error(result, "--steps 401", "400 steps", "simulation.duration")
    assert not out.exists()


def test_the_log_records_the_versions_that_shape_its_numbers(paper_log):
    from formcli.log.reader import read_log

    recorded = read_log(paper_log).info.versions
    assert {"python", "formcli", "numpy", "numba", "osqp", "protobuf"} <= set(recorded)
    assert all(value and value != "not installed" for value in recorded.values())


def _summary_numbers(summary: dict) -> list[str]:
    """Every number the text summary shows, formatted as it shows them."""
    from formcli.terminal.tables import fixed

    numbers = []
    for robot in summary["robots"].values():
        for key in ("tau_r", "tau_l", "speed", "omega"):
            numbers += [fixed(v, 4) for v in robot[key]]  # (never -0.0000)
        if robot["final_distance_error_m"] is not None:
            numbers.append(f"{robot['final_distance_error_m']:+.2e}")
            numbers.append(f"{robot['final_angle_error_deg']:+.2e}")
    return numbers


@pytest.mark.parametrize("columns", [80, 200])
def test_run_summary_fits_the_terminal_without_cutting_a_value(tmp_path, columns):
    out = tmp_path / "paper.mcap"
    result = invoke("run", PAPER, "--out", out, "--steps", 20, env={"COLUMNS": str(columns)})
    assert result.exit_code == 0, result.output
    text = result.stdout
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= columns
    summary = json.loads(invoke("inspect", out, "--json").stdout)
    for name in summary["robots"]:
        assert name in text
    for number in _summary_numbers(summary):
        assert number in text, number
    assert "-0.0000" not in text
    for header in ("tau_r (N·m)", "omega (rad/s)", "dist. err (m)", "angle err (deg)"):
        assert header in text
    # one table when wide, one per concern at 80 columns
    assert text.count("┏") == (1 if columns == 200 else 3)


#: The commands in the order `formcli --help` lists them: the order of use.
HELP_COMMANDS = [
    "validate",
    "run",
    "inspect",
    "plot",
    "layout",
    "compare",
    "sweep",
    "solvers",
    "schema",
]


@pytest.mark.parametrize("command", HELP_COMMANDS)
def test_help_reads_cleanly_at_80_columns(command):
    result = invoke(command, "--help", env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    text = result.output
    assert " ." not in text  # a default swallowed as markup left "... write ."
    assert "``" not in text  # raw reST markup
    assert max(len(line) for line in text.splitlines()) <= 80
    # argument names in one style: upper case, as in the README (SCENARIO, LOG)
    for name in re.findall(r"Usage: \S+ \S+ \[OPTIONS\] (.*)", text)[0].split():
        assert name.strip("[].").isupper(), name
        assert "{" not in name, name  # not {SCENARIO}
    # an on/off flag takes no value: no <bool> after it (`--force true` is refused)
    assert "<bool>" not in text


def test_help_lists_the_commands_in_the_order_of_use():
    result = invoke("--help", env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    assert "<bool>" not in result.output
    listed = re.findall(r"^│ (\w[\w-]*) ", result.output, flags=re.MULTILINE)
    assert [name for name in listed if name in HELP_COMMANDS] == HELP_COMMANDS
    assert "order of use" in result.output


def test_help_paragraphs_are_reflowed_not_broken_at_source_lines():
    from formcli.cli.main import app

    for info in app.registered_commands:
        if info.hidden:
            continue
        for paragraph in (info.help or "").split("\n\n"):
            assert "\n" not in paragraph, (info.name, paragraph)
    text = " ".join(invoke("run", "--help", env={"COLUMNS": "200"}).output.split())
    assert "3 aborted (a QP not solved under 'on_failure: abort', or a non-finite number)" in text


@pytest.mark.parametrize("command", ["run", "plot"])
def test_out_help_shows_its_default(command):
    text = " ".join(invoke(command, "--help", env={"COLUMNS": "200"}).output.split())
    default = "SCENARIO-SOLVER.mcap" if command == "run" else "LOG-STEM-plots/ beside LOG"
    assert f"[default: ({default})]" in text


def test_shell_completion_is_offered(monkeypatch):
    import shellingham
    from cli_helpers import runner

    from formcli.cli.main import app

    # typer finds the shell by its parent processes, which a detached run (no shell above
    # it) does not have: the shell here is bash, whatever started the tests
    monkeypatch.setattr(shellingham, "detect_shell", lambda: ("bash", "/bin/bash"))
    script = runner.invoke(app, ["--show-completion"], prog_name="formcli")
    assert script.exit_code == 0, script.output
    assert "_FORMCLI_COMPLETE=complete_bash" in script.output
    env = {"_FORMCLI_COMPLETE": "complete_bash", "COMP_WORDS": "formcli ru", "COMP_CWORD": "1"}
    completed = runner.invoke(app, [], prog_name="formcli", env=env)
    assert completed.output.split() == ["run"]
    assert "--install-completion" in invoke("--help").output


def test_a_misspelt_solver_name_gets_a_suggestion(tmp_path):
    result = invoke("run", PAPER, "--solver", "osq", "--out", tmp_path / "x.mcap")
    assert_user_error(result, "--solver osq", "did you mean 'osqp'?", "registered solvers")
    assert not list(tmp_path.iterdir())


def test_inspect_names_the_file_once_and_points_a_scenario_to_run():
    result = invoke("inspect", PAPER)
    assert_user_error(result, "is not an MCAP file", f"formcli run {PAPER}")
    first_line = result.output.splitlines()[0]
    assert first_line.count(str(PAPER)) == 2  # the file, then the `formcli run` hint
    assert f"{PAPER}: {PAPER}" not in result.output


def test_inspect_a_directory_exits_2(tmp_path):
    assert_user_error(invoke("inspect", tmp_path), "is a directory")


def test_validate_and_run_say_when_dt_is_coarse_for_the_default_horizon(tmp_path, write_scenario):
    """No mpc.horizon: at dt = 1 s (3 steps) a warning line and exit 0; at dt = 1.5 s
    (2 steps, nothing can steer) exit 2 naming simulation.dt and the fix."""
    text = (SCENARIOS / "offslot.yaml").read_text(encoding="utf-8")
    assert "\nmpc:" not in text and "dt: 0.05, duration: 20.0" in text
    path = write_scenario(text.replace("dt: 0.05, duration: 20.0", "dt: 1.0, duration: 20.0"))
    line = next(i + 1 for i, t in enumerate(text.splitlines()) if t.startswith("simulation:"))
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"OK: {path}:") and len(result.stdout.splitlines()) == 1
    assert f"warning: {path}:{line}:" in result.stderr and "simulation.dt:" in result.stderr
    assert "3 steps of dt = 1 s" in result.stderr
    result = invoke("run", path, "--out", tmp_path / "coarse.mcap", "--steps", "2")
    assert result.exit_code == 0, result.output
    assert "3 steps of dt = 1 s" in result.stderr
    path = write_scenario(text.replace("dt: 0.05, duration: 20.0", "dt: 1.5, duration: 21.0"))
    assert_user_error(
        invoke("validate", path), f"{path}:{line}:", "simulation.dt:", "use dt <= 1 s"
    )
    assert invoke("validate", SCENARIOS / "offslot.yaml").stderr == ""  # dt = 0.05 s: silent


def _horizon_line(text: str) -> int:
    return next(i + 1 for i, t in enumerate(text.splitlines()) if t.strip().startswith("horizon:"))


def test_a_horizon_longer_than_the_run_is_refused_at_its_field(write_scenario, paper_data):
    """`mpc.horizon: 50000` in a 20 s run at dt = 0.05 s (2500 s ahead) validated and then
    aborted cryptically at the first step: it is an error at the field, with the fix."""
    paper_data["mpc"]["horizon"] = 50000
    path = write_scenario(paper_data)
    line = _horizon_line(path.read_text())
    for command in ("validate", "run"):
        assert_user_error(
            invoke(command, path),
            f"{path}:{line}:",
            "mpc.horizon: looks 2500 s ahead (50,000 steps of dt = 0.05 s), longer than the run",
            "at most 400 steps",
        )
    paper_data["mpc"]["horizon"] = 400  # exactly the run: allowed
    assert invoke("validate", write_scenario(paper_data)).exit_code == 0


def test_an_ill_conditioned_first_qp_is_a_warning_at_the_horizon(write_scenario, paper_data):
    """The paper's robots with N = 400 (20 s): the first Hessian's condition number is about
    4e11, above 1e10 (and far below the 1e15 that is refused); N = 20 is about 5e5."""
    paper_data["mpc"]["horizon"] = 400
    path = write_scenario(paper_data)
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output
    assert f"warning: {path}:{_horizon_line(path.read_text())}:" in result.stderr
    assert "mpc.horizon: makes the QP ill-conditioned" in result.stderr
    assert "warning" not in invoke("validate", PAPER).stderr


def test_an_abort_says_its_cause_once(write_scenario, paper_data, tmp_path):
    """The abort's message is the error line; the status line does not repeat it."""
    paper_data["mpc"]["torque_limits"] = {"min": [-0.12, -0.12], "max": [0.12, 0.12]}
    paper_data["solver"] = {"name": "sdn", "options": {"max_iter": 1}}
    out = tmp_path / "abort.mcap"
    result = invoke("run", write_scenario(paper_data), "--out", out)
    assert result.exit_code == 3, result.output
    assert result.output.count("did not solve the QP") == 1, result.output
    assert result.output.count("solver.on_failure: hold") == 1
    assert f"status: aborted; log: {out}" in result.output
    # inspect, which prints no error line, keeps the message on its status line
    assert "did not solve the QP" in invoke("inspect", out).output
