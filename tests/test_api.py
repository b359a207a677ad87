"""Tests of formcli.api: loading from files and dicts with the CLI's errors, runs as numpy and
pandas, the same object from a log, the numbers of ``formcli inspect --json``, and the example
that uses it."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from cli_helpers import invoke
from paths import PAPER, ROOT

import formcli
from formcli.errors import ScenarioError, UserError
from formcli.verdict import FormationVerdict

STEPS = 40


@pytest.fixture(scope="module")
def logged(tmp_path_factory) -> tuple[formcli.Run, Path]:
    """A short paper run through the API, its log kept."""
    log = tmp_path_factory.mktemp("api") / "paper.mcap"
    return formcli.run(PAPER, steps=STEPS, log=log), log


def test_the_api_is_exported_from_the_package() -> None:
    for name in ("load", "run", "read_run", "read_steps", "Run", "SolverStats", "FormationVerdict"):
        assert name in formcli.__all__ and getattr(formcli, name) is getattr(formcli.api, name)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = formcli.nope


def test_load_a_file_and_the_same_dict(paper_data) -> None:
    from_file = formcli.load(PAPER)
    from_dict = formcli.load(paper_data)
    assert from_file.scenario == from_dict.scenario
    assert str(from_dict.path) == "<dict>"
    assert yaml.safe_load(from_dict.text) == yaml.safe_load(from_file.text)
    assert formcli.load(from_file) is from_file


def test_a_changed_model_is_validated_again() -> None:
    scenario = formcli.load(PAPER).scenario
    shorter = scenario.model_copy(update={"name": "short"})
    assert formcli.load(shorter).scenario == shorter
    broken = scenario.model_copy(update={"robots": []})  # model_copy does not validate
    with pytest.raises(ScenarioError, match=r"robots: should have at least 1 item \(found 0\)"):
        formcli.load(broken)


def test_a_dict_takes_tuples_and_numpy_values(paper_data) -> None:
    paper_data["mpc"]["Q"] = np.array([100.0, 500.0, 0.1])
    paper_data["robots"][0]["mass"] = np.float64(2.0)
    paper_data["mpc"]["R"] = (0.1, 0.1)
    assert formcli.load(paper_data).scenario == formcli.load(PAPER).scenario


def test_a_dict_has_the_errors_of_the_same_file(paper_data, write_scenario) -> None:
    paper_data["robots"][0]["mass"] = -2.0
    paper_data["mpc"]["control_horizon"] = 30
    paper_data["leader_reference"]["sped"] = 1.0
    paper_data["solver"]["name"] = "osq"
    path = write_scenario(paper_data)
    with pytest.raises(ScenarioError) as from_file:
        formcli.load(path)
    with pytest.raises(ScenarioError) as from_dict:
        formcli.load(paper_data)
    file_problems = {(p.location, p.message) for p in from_file.value.problems}
    dict_problems = {(p.location, p.message) for p in from_dict.value.problems}
    assert dict_problems == file_problems and len(dict_problems) == 4
    assert all(p.line is None for p in from_dict.value.problems)
    text = str(from_dict.value)
    assert "<dict>: 4 problems" in text
    assert "<dict>: robots.0.mass: should be greater than 0 (found -2.0)" in text
    assert "did you mean 'speed_x'?" in text and "unknown solver 'osq'" in text


def test_a_missing_file_is_a_user_error(tmp_path) -> None:
    with pytest.raises(ScenarioError, match="does not exist"):
        formcli.load(tmp_path / "nope.yaml")
    with pytest.raises(UserError, match="does not exist"):
        formcli.read_run(tmp_path / "nope.mcap")


def test_a_run_as_numpy_arrays(logged) -> None:
    run, log = logged
    assert run.completed and run.status == "completed" and run.steps == STEPS
    assert run.log_path == log.resolve() and log.exists()
    assert list(run.robots) == ["leader", "follower1", "follower2"]
    assert run.followers == ["follower1", "follower2"]
    np.testing.assert_allclose(run.time, np.arange(STEPS) * 0.05, rtol=0, atol=1e-12)
    leader, follower = run.robots["leader"], run.robots["follower1"]
    assert leader.state.shape == (STEPS, 5) and leader.torque.shape == (STEPS, 2)
    assert np.all(np.isnan(leader.distance_error)) and leader.leader is None
    assert follower.leader == "leader" and np.all(np.isfinite(follower.distance_error))
    assert np.all(follower.converged)
    # the paper's followers start in their slots and stay within a few millimetres (3.97 mm
    # at its largest here: the bounds are far from it, not within rounding)
    assert 2e-3 < np.max(np.abs(follower.distance_error)) < 8e-3


def test_a_run_as_pandas_frames(logged) -> None:
    run, _ = logged
    one = run.frame("follower1")
    assert one.index.name == "time" and len(one) == STEPS
    np.testing.assert_array_equal(one["x"].to_numpy(), run.robots["follower1"].state[:, 0])
    np.testing.assert_array_equal(one["tau_l"].to_numpy(), run.robots["follower1"].torque[:, 1])
    np.testing.assert_array_equal(
        one["angle_error_deg"].to_numpy(), run.robots["follower1"].angle_error_deg
    )
    assert set(one["status"]) == {"solved"}
    every = run.frame()
    assert list(every.columns[:3]) == ["robot", "step", "time"]
    assert len(every) == 3 * STEPS
    assert every.groupby("robot").size().to_dict() == {n: STEPS for n in run.robots}
    back = every[every.robot == "follower1"].set_index("time").drop(columns="robot")
    pd.testing.assert_frame_equal(back, one[back.columns], check_names=False)
    with pytest.raises(KeyError, match="robots: leader, follower1, follower2"):
        run.frame("nobody")


def test_read_run_gives_the_same_run(logged) -> None:
    run, log = logged
    again = formcli.read_run(log)
    assert again.summary == run.summary
    assert again.solver_stats == run.solver_stats and again.verdict == run.verdict
    pd.testing.assert_frame_equal(again.frame(), run.frame())


def test_read_steps_gives_the_runs_steps_one_at_a_time(logged, tmp_path) -> None:
    run, log = logged
    steps = formcli.read_steps(log)
    first = next(steps)
    assert first.names == tuple(run.robots) and first.step == 0 and first.time == run.time[0]
    rest = list(steps)
    assert len(rest) + 1 == run.steps
    last = rest[-1]
    for i, robot in enumerate(run.robots.values()):
        np.testing.assert_array_equal(last.state[i], robot.state[-1])
        np.testing.assert_array_equal(last.torque[i], robot.torque[-1])
        assert last.iterations[i] == robot.iterations[-1]
        assert last.distance_error[i] == robot.distance_error[-1] or robot.role == "leader"
    with pytest.raises(formcli.UserError, match="does not exist"):
        formcli.read_steps(tmp_path / "missing.mcap")


def test_statistics_and_verdict_are_those_of_inspect(logged) -> None:
    run, log = logged
    result = invoke("inspect", log, "--json")
    assert result.exit_code == 0, result.output
    inspected = json.loads(result.output)
    stats = inspected["solver_stats"]
    assert run.solver_stats.solve_time_ms_median == stats["solve_time_ms"]["median"]
    assert run.solver_stats.solve_time_ms_p99 == stats["solve_time_ms"]["p99"]
    assert run.solver_stats.solve_time_ms_max == stats["solve_time_ms"]["max"]
    assert run.solver_stats.iterations_median == stats["iterations"]["median"]
    assert run.solver_stats.iterations_max == stats["iterations"]["max"]
    assert run.solver_stats.not_converged == stats["not_converged"] == 0
    assert isinstance(run.verdict, FormationVerdict)
    assert run.verdict.to_json() == inspected["formation"]
    assert run.verdict.end_s == pytest.approx((STEPS - 1) * 0.05)
    for name, (distance, angle) in run.final_errors().items():
        assert distance == inspected["robots"][name]["final_distance_error_m"]
        assert angle == inspected["robots"][name]["final_angle_error_deg"]
    # the log's own record of the run carries the verdict, as formcli run writes it
    assert run.log.result.extra["formation"] == inspected["formation"]


def test_the_api_run_equals_the_cli_run(logged, tmp_path) -> None:
    run, _ = logged
    out = tmp_path / "cli.mcap"
    result = invoke("run", PAPER, "--out", out, "--steps", STEPS)
    assert result.exit_code == 0, result.output
    cli = formcli.read_run(out)
    numbers = ["x", "y", "psi", "u", "omega", "tau_r", "tau_l", "distance_error"]
    pd.testing.assert_frame_equal(cli.frame()[numbers], run.frame()[numbers], rtol=0, atol=1e-12)
    assert cli.verdict.to_json() == run.verdict.to_json()


def test_a_run_from_a_dict_without_a_log(paper_data) -> None:
    paper_data["mpc"]["horizon"] = 10
    run = formcli.run(paper_data, steps=5)
    assert run.log_path is None and run.steps == 5
    assert yaml.safe_load(run.log.info.scenario_text) == paper_data


def test_an_existing_log_is_kept_without_force(logged, tmp_path) -> None:
    run, _ = logged
    log = tmp_path / "keep.mcap"
    log.write_bytes(b"precious")
    with pytest.raises(UserError, match="exists; pass force=True"):
        formcli.run(PAPER, steps=3, log=log)
    assert log.read_bytes() == b"precious"
    replaced = formcli.run(PAPER, steps=3, log=log, force=True)
    assert replaced.steps == 3 and formcli.read_run(log).steps == 3


def test_bad_run_arguments_are_user_errors(tmp_path) -> None:
    with pytest.raises(UserError, match="the scenario has 400 steps"):
        formcli.run(PAPER, steps=401)
    with pytest.raises(UserError, match="does not exist; create it first"):
        formcli.run(PAPER, steps=3, log=tmp_path / "no" / "run.mcap")
    with pytest.raises(UserError, match="is the scenario file itself"):
        formcli.run(PAPER, steps=3, log=PAPER, force=True)
    with pytest.raises(UserError, match="osq"):
        formcli.run(PAPER, steps=3, solver="osq")


def test_an_aborted_run_returns_with_a_warning(paper_data) -> None:
    data = copy.deepcopy(paper_data)
    # a pose limit no input can meet: the first QP is infeasible and on_failure is abort
    data["mpc"]["output_limits"] = {"min": [None, 1.0, None], "max": [None, 2.0, None]}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = formcli.run(data, steps=10)
    assert run.status == "aborted" and not run.completed
    assert "step 0" in run.message
    assert [w.category for w in caught] == [RuntimeWarning]
    assert "the run aborted" in str(caught[0].message)
    assert run.robots["leader"].policy[0] == "abort"


def test_the_quickstart_example_runs(tmp_path) -> None:
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "api_quickstart.py"), "--steps", "30"]
        + ["--out", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert "paper / sdn: 30 steps of 0.05 s, completed" in result.stdout
    assert "follower1: final errors" in result.stdout and "formation" in result.stdout
    assert "no collision; closest pair " in result.stdout  # the safety line
    frame = pd.read_csv(out / "paper.csv")
    assert len(frame) == 3 * 30 and {"robot", "time", "distance_error"} <= set(frame.columns)
    assert (out / "distance_errors.png").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # nothing else written


# ------------------------------------------------ arguments of another type (issue 24)


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda: formcli.load(None), "source=None: expected a scenario file's path"),
        (lambda: formcli.load(3), "source=3: expected a scenario file's path"),
        (lambda: formcli.read_run(None), "path=None: expected a log file's path"),
        (lambda: formcli.read_steps(None), "path=None: expected a log file's path"),
        (lambda: formcli.run(PAPER, log=3), "log=3: expected a file path"),
        (lambda: formcli.run(PAPER, steps=True), "steps=True: expected a whole number"),
        (lambda: formcli.run(PAPER, steps=2.5), "steps=2.5: expected a whole number"),
        (lambda: formcli.run(PAPER, steps=math.nan), "steps=nan: expected a whole number"),
    ],
)
def test_arguments_of_another_type_are_named(call, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(TypeError) as caught:
        call()
    assert str(caught.value).startswith(words)
    assert list(tmp_path.iterdir()) == []  # nothing ran, nothing was written


def test_data_that_holds_itself_is_a_user_error():
    data = yaml.safe_load(PAPER.read_text())
    data["mpc"]["again"] = data
    with pytest.raises(formcli.UserError, match=r"<dict>: mpc\.again: holds itself"):
        formcli.load(data)
    deep: dict = {}
    node = deep
    for _ in range(5000):  # no cycle, but beyond Python's recursion
        node["a"] = node = {}
    data = yaml.safe_load(PAPER.read_text())
    with pytest.raises(formcli.UserError, match="nests deeper than 32 levels"):
        formcli.load({**data, "deep": deep})


@pytest.mark.parametrize("force", ["no", 1, None, 0.0])
def test_force_must_be_a_bool_and_nothing_is_overwritten(tmp_path, force):
    """Issue 25: ``formcli.run(src, log="existing.mcap", force="no")`` overwrote the file
    ("no" is true). Now a ``TypeError`` naming ``force``, the file as it was."""
    existing = tmp_path / "existing.mcap"
    existing.write_bytes(b"mine")
    with pytest.raises(TypeError, match=r"run\(force=\.\.\.\) must be True or False"):
        formcli.run(PAPER, steps=2, log=existing, force=force)
    assert existing.read_bytes() == b"mine"


@pytest.mark.parametrize("steps", [True, 2.5, "3", float("nan"), 3.0])
def test_steps_must_be_an_int(tmp_path, steps):
    """Issue 25: ``steps=True`` and ``steps=2.5`` were accepted, ``"3"`` and NaN crashed
    deep inside. Now a ``TypeError`` naming ``steps``; numpy integers are ints."""
    with pytest.raises(TypeError, match=r"^steps=.*: expected a whole number of steps \(int\)"):
        formcli.run(PAPER, steps=steps, log=tmp_path / "r.mcap")
    assert list(tmp_path.iterdir()) == []
    assert formcli.run(PAPER, steps=np.int64(2)).steps == 2
