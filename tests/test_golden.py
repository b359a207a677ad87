"""Golden logs: the shipped scenarios still produce the stored logs, message by message.

When a change is meant to alter the numbers, regenerate the goldens on purpose with
``python -m formcli.golden regenerate`` (from the repository root) and commit them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from log_records import decode_all, make_info, make_step
from paths import PAPER

from formcli import golden
from formcli.golden import CASES, DEFAULT_TOLERANCE, Difference, Tolerance, compare_logs
from formcli.log.writer import RunLogWriter
from formcli.records import RunSummary


@pytest.fixture(scope="module")
def reruns(tmp_path_factory) -> dict[str, Path]:
    """Every golden case run again now."""
    out = tmp_path_factory.mktemp("golden")
    return {case.name: golden.run_case(case, out / f"{case.name}.mcap") for case in CASES}


def test_goldens_exist_and_come_from_shipped_scenarios() -> None:
    assert {c.solver for c in CASES} >= {"sdn", "osqp"}
    for case in CASES:
        assert case.scenario_path() == PAPER
        assert case.golden_path().is_file(), "run `python -m formcli.golden regenerate`"


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_rerun_matches_golden(case, reruns) -> None:
    difference = compare_logs(case.golden_path(), reruns[case.name])
    assert difference is None, f"{case.name} differs from its golden: {difference}"


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_every_message_of_a_paper_log_decodes_from_its_schemas(case, reruns) -> None:
    for path in (case.golden_path(), reruns[case.name]):
        messages = decode_all(path)
        schemas = {d.topic: d.schema for d in messages}
        assert schemas["/scene"] == schemas["/scene/static"] == "foxglove.SceneUpdate"
        assert schemas["/scene/trails"] == "foxglove.SceneUpdate"
        assert schemas["/tf"] == "foxglove.FrameTransforms"
        assert schemas["/robots/follower1/state"] == "formcli.RobotStep"
        assert schemas["/robots/follower1/solver"] == "formcli.SolverStep"
        counts = {t: sum(d.topic == t for d in messages) for t in schemas}
        assert counts["/robots/leader/state"] == counts["/tf"] == counts["/scene"] == case.steps
        # every message decoded into its schema's class, with its fields set
        assert all(d.message.DESCRIPTOR.full_name == d.schema for d in messages)
        assert all(d.message.ByteSize() > 0 for d in messages if d.topic != "/events")


def test_a_changed_model_constant_fails_and_names_where(tmp_path: Path, reruns) -> None:
    data = yaml.safe_load(PAPER.read_text())
    for robot in data["robots"]:
        robot["mass"] = 2.1  # kg, against the paper's 2.0
    scenario = tmp_path / "heavier.yaml"
    scenario.write_text(yaml.safe_dump(data))
    case = CASES[0]
    actual = golden.run_case(case, tmp_path / "heavier.mcap", scenario=scenario)
    difference = compare_logs(case.golden_path(), actual)
    assert difference is not None
    # the state at step 0 is the initial state; the first torque already feels the mass
    assert (difference.topic, difference.step, difference.field) == (
        "/robots/leader/state",
        0,
        "tau_r",
    )
    assert isinstance(difference.golden, float) and isinstance(difference.actual, float)
    assert abs(difference.golden - difference.actual) > 1e-4
    text = str(difference)
    for part in ("topic /robots/leader/state", "step 0", "field tau_r", "golden ", "actual "):
        assert part in text, text
    assert repr(difference.golden) in text and repr(difference.actual) in text


# -- the comparison itself, on synthetic logs (fast) -----------------------------------------


def write(path: Path, steps: list, n: int | None = None) -> Path:
    info = make_info(len(steps))
    with RunLogWriter(path, info) as w:
        for s in steps:
            w.write_step(s)
        w.close(RunSummary("completed", len(steps) if n is None else n))
    return path


def synthetic(n: int = 8, solve_time: float | None = 0.002) -> list:
    info = make_info(n)
    return [make_step(k, info, solve_time=solve_time) for k in range(n)]


def changed(steps: list, k: int, i: int, **changes: object) -> list:
    steps = list(steps)
    robots = list(steps[k].robots)
    robots[i] = dataclasses.replace(robots[i], **changes)
    steps[k] = dataclasses.replace(steps[k], robots=tuple(robots))
    return steps


def test_identical_logs_agree(tmp_path: Path) -> None:
    steps = synthetic()
    assert (
        compare_logs(write(tmp_path / "a.mcap", steps), write(tmp_path / "b.mcap", steps)) is None
    )


def test_solve_times_are_not_compared(tmp_path: Path) -> None:
    a = write(tmp_path / "a.mcap", synthetic(solve_time=0.002))
    b = write(tmp_path / "b.mcap", synthetic(solve_time=0.009))
    assert compare_logs(a, b) is None


def test_differences_below_the_tolerance_pass(tmp_path: Path) -> None:
    steps = synthetic()
    x = steps[3].robots[1].state.copy()
    x[0] *= 1 + 1e-12
    a = write(tmp_path / "a.mcap", steps)
    b = write(tmp_path / "b.mcap", changed(steps, 3, 1, state=x))
    assert compare_logs(a, b) is None


def test_first_difference_names_topic_step_and_field(tmp_path: Path) -> None:
    steps = synthetic()
    tau = steps[5].robots[2].torque + np.array([0.0, 1e-3])
    a = write(tmp_path / "a.mcap", steps)
    b = write(tmp_path / "b.mcap", changed(steps, 5, 2, torque=tau))
    d = compare_logs(a, b)
    assert isinstance(d, Difference)
    assert (d.topic, d.step, d.log_time, d.field) == (
        "/robots/follower2/state",
        5,
        250_000_000,
        "tau_l",
    )
    assert d.actual - d.golden == pytest.approx(1e-3)
    assert "tolerance" in d.note


def test_a_moved_robot_is_found_in_the_scene_too(tmp_path: Path) -> None:
    steps = synthetic()
    ref = steps[2].robots[1].reference.copy()
    ref[0] += 0.5
    a = write(tmp_path / "a.mcap", steps)
    b = write(tmp_path / "b.mcap", changed(steps, 2, 1, reference=ref))
    d = compare_logs(a, b)
    assert (d.topic, d.step, d.field) == ("/robots/follower1/state", 2, "ref_x")
    assert d.differing_messages >= 2  # the state and the scene's desired pose
    # the scene alone: compare with the state topics skipped
    skip = {("formcli.RobotStep", "ref_x"), ("formcli.RobotStep", "tracking_error")}
    tol = Tolerance(skip=DEFAULT_TOLERANCE.skip | skip)
    d = compare_logs(a, b, tol)
    assert d.topic == "/scene" and d.step == 2
    assert d.field.startswith("entities[") and d.field.endswith("position.x"), d.field


def test_counts_strings_and_metadata_are_exact(tmp_path: Path) -> None:
    steps = synthetic()
    a = write(tmp_path / "a.mcap", steps)
    d = compare_logs(a, write(tmp_path / "short.mcap", steps[:-1]))
    assert (d.topic, d.field, d.golden, d.actual) == (
        "/robots/follower1/solver",  # the first topic, in name order, whose count differs
        "message count",
        8,
        7,
    )
    s = steps[4].robots[0].solve
    d = compare_logs(
        a,
        write(
            tmp_path / "b.mcap", changed(steps, 4, 0, solve=dataclasses.replace(s, iterations=99))
        ),
    )
    assert (d.topic, d.step, d.field, d.actual) == ("/robots/leader/solver", 4, "iterations", 99)
    d = compare_logs(a, write(tmp_path / "c.mcap", steps, n=3))
    assert (d.topic, d.field) == ("metadata formcli.result", "steps")


def test_nan_equals_nan() -> None:
    tol = Tolerance()
    assert tol.close(float("nan"), float("nan"))
    assert not tol.close(float("nan"), 0.0)
    assert tol.close(float("inf"), float("inf")) and not tol.close(float("inf"), 1e300)
    assert tol.close(1.0, 1.0 + 5e-8) and not tol.close(1.0, 1.0 + 2e-7)
    assert tol.close(0.0, 5e-10) and not tol.close(0.0, 2e-9)


def test_metadata_json_floats_are_within_the_tolerance_the_rest_exact() -> None:
    import json

    from formcli.golden import _same_json

    tol = Tolerance()
    doc = {"formation": {"reached": True, "error": 0.4873639586742941}, "uses": {"hold": 2}}
    moved = json.loads(json.dumps(doc))
    moved["formation"]["error"] *= 1 + 1e-13  # another CPU's last digits
    assert _same_json(json.dumps(doc), json.dumps(moved), tol)
    moved["formation"]["error"] *= 1 + 1e-5  # a real change
    assert not _same_json(json.dumps(doc), json.dumps(moved), tol)
    flipped = json.loads(json.dumps(doc))
    flipped["formation"]["reached"] = False
    assert not _same_json(json.dumps(doc), json.dumps(flipped), tol)
    counted = json.loads(json.dumps(doc))
    counted["uses"]["hold"] = 3
    assert not _same_json(json.dumps(doc), json.dumps(counted), tol)
    assert not _same_json("not json", "not json either", tol)
