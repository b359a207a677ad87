"""Tests of formcli.scenario: the paper's scenario file and the errors of invalid files.

Every error must name the field and its line: ``FILE:LINE:COLUMN: field.path: message``.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from formcli.errors import ScenarioError, UserError
from formcli.scenario import FallbackPolicy, Scenario, load_scenario, read_scenario
from formcli.scenario.trajectory import StraightQuadratic, Waypoints

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.yaml"
PAPER_TEXT = PAPER.read_text(encoding="utf-8")
PAPER_DATA = yaml.safe_load(PAPER_TEXT)


# ------------------------------------------------------------------------ paper.yaml


def test_paper_scenario_has_table_one_values():
    scenario, text = load_scenario(PAPER)
    assert text == PAPER.read_text(encoding="utf-8")
    assert isinstance(scenario, Scenario)
    assert scenario.mpc.Q == (100.0, 500.0, 0.1)
    assert scenario.mpc.R == (0.1, 0.1)
    assert scenario.mpc.control_horizon <= scenario.mpc.horizon
    assert scenario.simulation.dt == 0.05
    assert [r.name for r in scenario.robots] == ["leader", "follower1", "follower2"]
    for robot in scenario.robots:  # §IV: same mass and size
        assert (robot.mass, robot.wheel_radius, robot.half_axle, robot.inertia) == (
            2.0,
            0.05,
            0.05,
            1.0,
        )
    followers = {f.name: f for f in scenario.formation.followers}
    assert followers["follower1"].leader == followers["follower2"].leader == "leader"
    assert followers["follower1"].distance == followers["follower2"].distance == 2.1
    assert followers["follower1"].angle_deg == 16.7
    assert followers["follower2"].angle_deg == 163.3
    assert scenario.root == "leader"
    assert [r.name for r in scenario.control_order()][0] == "leader"
    ref = scenario.leader_reference
    assert isinstance(ref, StraightQuadratic)
    assert ref.speed_x == 1.0 and ref.curvature == 0.00625
    assert scenario.solver.on_failure == "abort"  # the default policy
    assert scenario.mpc.soft_output_limits is None


def test_paper_scenario_settings_arrays():
    scenario, _ = load_scenario(PAPER)
    s = scenario.mpc.settings()
    np.testing.assert_array_equal(s.Q, [100.0, 500.0, 0.1])
    np.testing.assert_array_equal(s.R, [0.1, 0.1])
    np.testing.assert_array_equal(s.tau_min, [-0.5, -0.5])
    np.testing.assert_array_equal(s.tau_max, [0.5, 0.5])
    # unset limits are unbounded (null in the file)
    assert np.all(np.isinf(s.dtau_min)) and np.all(s.dtau_min < 0)
    assert np.all(np.isinf(s.y_max)) and np.all(s.y_max > 0)
    assert s.slack_penalty is None
    params = scenario.robot("leader").params()
    assert (params.mass, params.wheel_radius, params.half_axle, params.inertia) == (
        2.0,
        0.05,
        0.05,
        1.0,
    )
    np.testing.assert_allclose(
        scenario.robot("follower1").initial_state.vector(), [-0.6, 2.01, 0.0, 0.85, 0.0]
    )


def test_null_limit_is_unbounded(tmp_path):
    data = copy.deepcopy(PAPER_DATA)
    data["mpc"]["output_limits"] = {"min": [None, -3.0, None], "max": [None, 3.0, None]}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    s = load_scenario(path)[0].mpc.settings()
    np.testing.assert_array_equal(s.y_min, [-np.inf, -3.0, -np.inf])
    np.testing.assert_array_equal(s.y_max, [np.inf, 3.0, np.inf])


def test_chain_of_followers_is_valid(tmp_path):
    data = copy.deepcopy(PAPER_DATA)
    data["formation"]["followers"][1]["leader"] = "follower1"
    path = tmp_path / "chain.yaml"
    path.write_text(yaml.safe_dump(data))
    scenario, _ = load_scenario(path)
    assert [r.name for r in scenario.control_order()] == ["leader", "follower1", "follower2"]


def test_policies_and_soft_limits_are_read(tmp_path):
    text = re.sub(r"\n  on_failure:[^\n]*", "", PAPER_TEXT)  # replaced by the case below
    text = text.replace(
        "  name: sdn\n",
        "  name: sdn\n  on_failure: {fallback: osqp, options: {eps_abs: 1e-9}, then: hold}\n",
    ).replace(
        "  linearise: shifted\n",
        "  linearise: shifted\n  output_limits: {min: [null, -3, null], max: [null, 3, null]}\n"
        "  soft_output_limits: {penalty: 1e4}\n",
    )
    path = tmp_path / "p.yaml"
    path.write_text(text)
    scenario, _ = load_scenario(path)
    policy = scenario.solver.on_failure
    assert isinstance(policy, FallbackPolicy)
    assert (policy.fallback, policy.options, policy.then) == ("osqp", {"eps_abs": 1e-9}, "hold")
    assert scenario.solver.policy_name() == "fallback:osqp"
    settings = scenario.mpc.settings()
    assert settings.slack_penalty == 1e4  # `1e4` is a number (YAML 1.2), not the text "1e4"
    assert settings.slack_linear_penalty == 0.0
    for word in ("hold", "abort"):
        path.write_text(re.sub(r"\n  on_failure:[^\n]*", f"\n  on_failure: {word}", PAPER_TEXT))
        assert load_scenario(path)[0].solver.policy_name() == word


def test_short_waypoint_path_holds_its_last_point(tmp_path):
    """The documented rule: a path shorter than duration * speed stops at its last point."""
    data = copy.deepcopy(PAPER_DATA)
    data["leader_reference"] = {"type": "waypoints", "points": [[0, 0], [3, 0], [3, 2]]}
    path = tmp_path / "w.yaml"
    path.write_text(yaml.safe_dump(data))
    scenario, _ = load_scenario(path)  # 5 m of path, 20 m of run: allowed
    ref = scenario.leader_reference
    assert isinstance(ref, Waypoints)
    end = ref.poses(np.array([5.0, 12.0, 20.0]))
    np.testing.assert_allclose(end[:, :2], [[3.0, 2.0]] * 3)
    np.testing.assert_allclose(end[:, 2], np.pi / 2)


# -------------------------------------------------------------------------- errors


def _write(tmp_path, mutate=None, text=None, name="bad.yaml"):
    path = tmp_path / name
    if text is None:
        data = copy.deepcopy(PAPER_DATA)
        if mutate is not None:
            mutate(data)
        text = yaml.safe_dump(data, sort_keys=False)
    path.write_text(text, encoding="utf-8")
    return path


def _error(path) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message
    assert isinstance(info.value, UserError) and info.value.exit_code == 2
    assert info.value.path == Path(path)
    return message


def _line(path: Path, needle: str, nth: int = 0, after: str | None = None) -> int:
    """1-based number of the ``nth`` line of ``path`` that contains ``needle`` (and does not
    go on with a digit), after the first line containing ``after`` if given."""
    text = path.read_text().splitlines()
    start = 0 if after is None else next(i for i, t in enumerate(text) if after in t)
    pattern = re.compile(re.escape(needle) + r"(?![0-9])")
    lines = [i + 1 for i, t in enumerate(text) if i >= start and pattern.search(t)]
    assert len(lines) > nth, f"{needle!r} not in {path}"
    return lines[nth]


def _assert_at(message: str, path: Path, location: str, line: int) -> None:
    """``message`` has a problem ``PATH:LINE:COL: location:``."""
    pattern = re.escape(f"{path}:{line}:") + r"\d+: " + re.escape(f"{location}:")
    assert re.search(pattern, message), f"no {location} at line {line} in:\n{message}"


def _set(section, key, value):
    def mutate(data):
        target = data
        for part in section:
            target = target[part]
        target[key] = value

    return mutate


# case: (mutation, location, words in the message, text on the offending line, nth match)
FIELD_CASES = {
    "unknown key, top level": (
        _set((), "solvr", {"name": "sdn"}),
        "solvr",
        "unknown key",
        "solvr:",
        0,
    ),
    "unknown key, nested": (_set(("mpc",), "horizn", 5), "mpc.horizn", "did you mean", "horizn", 0),
    "unknown key, in a list": (
        _set(("robots", 1), "colour", "red"),
        "robots.1.colour",
        "unknown key",
        "colour",
        0,
    ),
    "negative mass": (
        _set(("robots", 0), "mass", -1.25),
        "robots.0.mass",
        "greater than 0",
        "-1.25",
        0,
    ),
    "zero radius": (
        _set(("robots", 2), "wheel_radius", 0.0),
        "robots.2.wheel_radius",
        "found 0.0",
        "wheel_radius: 0.0",
        0,
    ),
    "zero inertia": (
        _set(("robots", 1), "inertia", 0),
        "robots.1.inertia",
        "greater than 0",
        "inertia: 0",
        0,
    ),
    "negative distance": (
        _set(("formation", "followers", 1), "distance", -2.1),
        "formation.followers.1.distance",
        "greater than 0",
        "-2.1",
        0,
    ),
    "wrong type": (_set(("mpc",), "horizon", "ten"), "mpc.horizon", "integer", "ten", 0),
    "zero horizon": (
        _set(("mpc",), "horizon", 0),
        "mpc.horizon",
        "greater than 0",
        "horizon: 0",
        0,
    ),
    "bad convention": (
        _set(("formation",), "convention", "polar"),
        "formation.convention",
        "'lateral' or 'heading'",
        "polar",
        0,
    ),
    "bad reference type": (
        _set(("leader_reference",), "type", "spiral"),
        "leader_reference",
        "'spiral'",
        "leader_reference:",
        0,
    ),
    "section of the wrong kind": (
        _set((), "simulation", [1, 2]),
        "simulation",
        "mapping",
        "simulation:",
        0,
    ),
    "zero dt": (_set(("simulation",), "dt", 0.0), "simulation.dt", "greater than 0", "dt: 0.0", 0),
    "negative duration": (
        _set(("simulation",), "duration", -5.0),
        "simulation.duration",
        "greater than 0",
        "duration: -5.0",
        0,
    ),
    "bad policy": (
        _set(("solver",), "on_failure", "retry"),
        "solver.on_failure",
        "'abort' or 'hold'",
        "retry",
        0,
    ),
    "bad fallback key": (
        _set(("solver",), "on_failure", {"fallback": "osqp", "then": "retry"}),
        "solver.on_failure.then",
        "'abort' or 'hold'",
        "then: retry",
        0,
    ),
    "non-positive penalty": (
        _set(("mpc",), "soft_output_limits", {"penalty": -1.0}),
        "mpc.soft_output_limits.penalty",
        "greater than 0",
        "penalty: -1.0",
        0,
    ),
    "solver options that are not scalars": (
        _set(("solver",), "options", {"atol": [1, 2]}),
        "solver.options.atol",
        "valid number",
        "atol:",
        0,
    ),
}


@pytest.mark.parametrize("case", sorted(FIELD_CASES))
def test_field_errors_name_the_field_and_its_line(tmp_path, case):
    mutate, location, words, needle, nth = FIELD_CASES[case]
    path = _write(tmp_path, mutate)
    message = _error(path)
    _assert_at(message, path, location, _line(path, needle, nth))
    assert words in message


def test_missing_robots_points_at_the_top(tmp_path):
    path = _write(tmp_path, lambda d: d.pop("robots"))
    message = _error(path)
    assert f"{path}:1:1: robots: required field is missing" in message


def test_missing_follower_key_points_at_its_mapping(tmp_path):
    path = _write(tmp_path, lambda d: d["formation"]["followers"][1].pop("distance"))
    message = _error(path)
    line = _line(path, "- name: follower2", after="followers:")
    _assert_at(message, path, "formation.followers.1.distance", line)
    assert "required field is missing" in message


@pytest.mark.parametrize(
    ("old", "new", "location"),
    [
        ("mass: 2.0 ", "mass: .nan ", "robots.0.mass"),
        ("curvature: 0.00625", "curvature: .inf", "leader_reference.curvature"),
        ("dt: 0.05 ", "dt: -.inf ", "simulation.dt"),
        ("speed_x: 1.0 ", "speed_x: .NaN ", "leader_reference.speed_x"),
        ("Q: [100.0, 500.0, 0.1]", "Q: [100.0, .inf, 0.1]", "mpc.Q.1"),
        (
            "{min: [-0.5, -0.5], max: [0.5, 0.5]}",
            "{min: [-0.5, -0.5], max: [.inf, 0.5]}",
            "mpc.torque_limits.max.0",
        ),
        (
            "heading_deg: 0.0, speed: 0.85",
            "heading_deg: .nan, speed: 0.85",
            "robots.0.initial_state.heading_deg",
        ),
    ],
)
def test_non_finite_numbers_are_rejected(tmp_path, old, new, location):
    assert old in PAPER_TEXT
    path = _write(tmp_path, text=PAPER_TEXT.replace(old, new, 1))
    message = _error(path)
    _assert_at(message, path, location, _line(path, new.strip()))
    assert "finite" in message


def test_control_horizon_longer_than_horizon(tmp_path):
    path = _write(tmp_path, text=PAPER_TEXT.replace("control_horizon: 3", "control_horizon: 30"))
    message = _error(path)
    _assert_at(message, path, "mpc.control_horizon", _line(path, "control_horizon: 30"))
    assert "horizon (N = 20; found 30)" in message


@pytest.mark.parametrize("limits", ["torque_limits", "torque_increment_limits", "output_limits"])
@pytest.mark.parametrize("low", [1.0, 0.5])  # above, and equal to, the max
def test_min_not_below_max(tmp_path, limits, low):
    size = 3 if limits == "output_limits" else 2
    bad = {"min": [-1.0] * size, "max": [0.5] * size}
    bad["min"][-1] = low
    path = _write(tmp_path, _set(("mpc",), limits, bad))
    message = _error(path)
    assert f"mpc.{limits}.min.{size - 1}:" in message
    assert f"must be below {limits}.max.{size - 1} = 0.5" in message
    assert f"{path}:{_line(path, f'- {low}', after=f'{limits}:')}:" in message


def test_increment_limits_must_allow_zero(tmp_path):
    bad = {"min": [0.01, -1.0], "max": [1.0, -0.01]}
    path = _write(tmp_path, _set(("mpc",), "torque_increment_limits", bad))
    message = _error(path)
    assert "mpc.torque_increment_limits.min.0:" in message
    assert "mpc.torque_increment_limits.max.1:" in message
    assert "zero increment" in message


def test_limits_with_wrong_length(tmp_path):
    bad = {"min": [-1.0], "max": [1.0, 1.0]}
    path = _write(tmp_path, _set(("mpc",), "torque_limits", bad))
    message = _error(path)
    _assert_at(message, path, "mpc.torque_limits.min", _line(path, "min:", 0))
    assert "needs 2 values (right, left)" in message and "found 1" in message


def test_negative_Q_and_zero_R(tmp_path):
    message = _error(_write(tmp_path, _set(("mpc",), "R", [0.0, 0.1])))
    assert "mpc.R.0:" in message and "> 0" in message
    message = _error(_write(tmp_path, _set(("mpc",), "Q", [-1.0, 0.0, 0.0])))
    assert "mpc.Q.0:" in message and ">= 0" in message
    assert "mpc.Q:" in message and "nothing is tracked" in message


def test_soft_limits_without_output_limits(tmp_path):
    path = _write(tmp_path, _set(("mpc",), "soft_output_limits", {"penalty": 10.0}))
    message = _error(path)
    _assert_at(message, path, "mpc.soft_output_limits", _line(path, "soft_output_limits"))
    assert "no effect" in message


def test_duplicate_robot_names(tmp_path):
    path = _write(tmp_path, _set(("robots", 2), "name", "follower1"))
    message = _error(path)
    _assert_at(message, path, "robots.2.name", _line(path, "name: follower1", 1))
    assert "robot names must be unique" in message and "robots.1.name" in message


def test_unknown_leader(tmp_path):
    path = _write(tmp_path, _set(("formation", "followers", 0), "leader", "ghost"))
    message = _error(path)
    _assert_at(message, path, "formation.followers.0.leader", _line(path, "leader: ghost"))
    assert "'ghost'" in message and "follower1" in message and "not a robot" in message


def test_follower_that_is_not_a_robot(tmp_path):
    def mutate(data):
        data["formation"]["followers"].append(
            {"name": "stranger", "leader": "leader", "distance": 1.0, "angle_deg": 0.0}
        )

    path = _write(tmp_path, mutate)
    message = _error(path)
    _assert_at(message, path, "formation.followers.2.name", _line(path, "stranger"))
    assert "'stranger'" in message and "not one of the robots" in message


def test_a_misspelt_leader_gets_the_closest_robot(tmp_path):
    path = _write(tmp_path, _set(("formation", "followers", 0), "leader", "leadr"))
    message = _error(path)
    assert "follows 'leadr', which is not a robot (did you mean 'leader'?)" in message


def test_an_empty_robot_list_is_one_problem(tmp_path):
    path = _write(tmp_path, lambda d: (d.update(robots=[]), d.pop("formation")))
    message = _error(path)
    assert "robots: should have at least 1 item (found 0)" in message
    assert "root leader" not in message  # a consequence of the empty list, not a second fault


def test_follower_listed_twice(tmp_path):
    def mutate(data):
        data["formation"]["followers"].append(
            {"name": "follower1", "leader": "follower2", "distance": 1.0, "angle_deg": 0.0}
        )

    message = _error(_write(tmp_path, mutate))
    assert "formation.followers.2.name:" in message and "listed twice" in message


def test_cycle(tmp_path):
    def mutate(data):
        data["formation"]["followers"][0]["leader"] = "follower2"
        data["formation"]["followers"][1]["leader"] = "follower1"

    path = _write(tmp_path, mutate)
    message = _error(path)
    assert "loops back" in message and "'follower1' -> 'follower2' -> 'follower1'" in message
    assert f"{path}:{_line(path, 'leader: follower2')}:" in message
    # the two followers left the leader without followers: that is fine (one root, leader)
    assert "exactly one robot" not in message


def test_self_follower_is_a_cycle(tmp_path):
    path = _write(tmp_path, _set(("formation", "followers", 0), "leader", "follower1"))
    message = _error(path)
    assert "loops back" in message and "'follower1' -> 'follower1'" in message


def test_everyone_a_follower_has_no_root(tmp_path):
    def mutate(data):
        data["formation"]["followers"].append(
            {"name": "leader", "leader": "follower1", "distance": 1.0, "angle_deg": 0.0}
        )

    message = _error(_write(tmp_path, mutate))
    assert "root leader" in message and "found 0" in message
    assert "loops back" in message


def test_two_roots(tmp_path):
    path = _write(tmp_path, lambda d: d["formation"]["followers"].pop())
    message = _error(path)
    assert "root leader" in message and "found 2" in message
    assert "leader" in message and "follower2" in message
    _assert_at(message, path, "robots.2.name", _line(path, "name: follower2"))
    assert "Add 'follower2' to formation.followers" in message


def test_initial_torque_outside_the_limits(tmp_path):
    path = _write(tmp_path, _set(("robots", 1), "initial_torque", [0.1, -0.75]))
    message = _error(path)
    _assert_at(message, path, "robots.1.initial_torque.1", _line(path, "- -0.75"))
    assert "inside mpc.torque_limits [-0.5, 0.5]" in message and "found -0.75" in message


def test_duration_not_a_whole_number_of_steps(tmp_path):
    path = _write(tmp_path, text=PAPER_TEXT.replace("duration: 20.0", "duration: 20.01"))
    message = _error(path)
    _assert_at(message, path, "simulation.duration", _line(path, "duration: 20.01"))
    assert "whole number of steps" in message and "use 20 or 20.05" in message


def test_duration_shorter_than_a_step(tmp_path):
    message = _error(_write(tmp_path, text=PAPER_TEXT.replace("duration: 20.0", "duration: 0.01")))
    assert "simulation.duration:" in message and "at least one step" in message


def test_reference_that_overflows_during_the_run(tmp_path):
    path = _write(tmp_path, text=PAPER_TEXT.replace("curvature: 0.00625", "curvature: 1.0e306"))
    message = _error(path)
    _assert_at(message, path, "leader_reference", _line(path, "leader_reference:"))
    assert "not a finite number at t = " in message


def test_duplicate_keys_are_reported(tmp_path):
    text = PAPER_TEXT.replace("    mass: 2.0 ", "    mass: 2.0\n    mass: 3.0 #", 1)
    path = _write(tmp_path, text=text)
    message = _error(path)
    _assert_at(message, path, "robots.0.mass", _line(path, "mass: 3.0"))
    assert f"duplicate key (first at line {_line(path, 'mass: 2.0')})" in message


def test_several_problems_are_all_reported_in_line_order(tmp_path):
    def mutate(data):
        data["robots"][0]["mass"] = -1.0
        data["mpc"]["horizn"] = 3
        data["mpc"]["control_horizon"] = 40  # hidden by the unknown key in Pydantic alone
        data["formation"]["followers"][0]["leader"] = "ghost"  # hidden by the mass error
        data["robots"][2]["initial_torque"] = [2.0, 0.0]

    path = _write(tmp_path, mutate)
    message = _error(path)
    assert "5 problems" in message
    order = [
        "robots.0.mass",
        "robots.2.initial_torque.0",
        "formation.followers.0.leader",
        "mpc.control_horizon",
        "mpc.horizn",
    ]
    positions = [message.index(f"{location}:") for location in order]
    lines = [int(re.search(rf":(\d+):\d+: {re.escape(o)}:", message)[1]) for o in order]
    assert lines == sorted(lines)
    assert positions == sorted(positions)


def test_every_mpc_and_solver_problem_is_reported_at_once(tmp_path):
    # Pydantic alone stops at control_horizon: 0 (a field error skips the model's own checks),
    # and an unknown fallback used to hide the options the primary solver rejects.
    def mutate(data):
        data["mpc"]["control_horizon"] = 0
        data["mpc"]["Q"] = [0.0, 0.0, 0.0]
        data["mpc"]["R"] = [0.1, -1.0]
        data["mpc"]["torque_limits"] = {"min": [-0.5, 0.75], "max": [0.5, 0.5]}
        data["mpc"]["torque_increment_limits"] = {"min": [0.25, -1.0], "max": [1.0, 1.0]}
        data["mpc"]["soft_output_limits"] = {"penalty": 10.0}
        data["solver"] = {
            "name": "sdn",
            "options": {"no_such_option": 1},
            "on_failure": {"fallback": "nosuch"},
        }

    path = _write(tmp_path, mutate)
    with pytest.raises(ScenarioError) as info:
        read_scenario(path, check_solvers=True)
    message = str(info.value)
    expected = [  # location, words of its message, its line
        ("mpc.control_horizon", "greater than 0", _line(path, "control_horizon: 0")),
        ("mpc.Q", "nothing is tracked", _line(path, "Q:")),
        ("mpc.R.1", "every weight must be > 0", _line(path, "- -1.0", after="R:")),
        ("mpc.torque_limits.min.1", "must be below", _line(path, "- 0.75")),
        ("mpc.torque_increment_limits.min.0", "zero increment", _line(path, "- 0.25")),
        ("mpc.soft_output_limits", "no effect", _line(path, "soft_output_limits:")),
        ("solver.options", "no_such_option", _line(path, "options:", after="solver:")),
        ("solver.on_failure.fallback", "unknown solver 'nosuch'", _line(path, "fallback:")),
    ]
    assert f"{len(expected)} problems" in message, message
    for location, words, line in expected:
        _assert_at(message, path, location, line)
        assert re.search(rf"{re.escape(location)}: [^\n]*{re.escape(words)}", message), location


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "missing.yaml"
    message = _error(path)
    assert "does not exist" in message


def test_directory_instead_of_file(tmp_path):
    message = _error(tmp_path)
    assert "cannot be read" in message


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("robots: [a, b\n  : ]: x\n", 2),
        ("mpc: {horizon: 3\n", 2),
        ("a: b: c\n", 1),
        ("\tkey: 1\n", 1),
        ("robots:\n  - name: a\n    mass: &x 1\n  - mass: *y\n", 4),
    ],
)
def test_not_yaml(tmp_path, text, line):
    path = _write(tmp_path, text=text)
    message = _error(path)
    assert "not valid YAML" in message
    assert f"{path}:{line}:" in message


def test_python_tags_are_not_constructed(tmp_path):
    path = _write(tmp_path, text="name: !!python/object/apply:os.system ['echo hacked']\n")
    message = _error(path)
    assert "not valid YAML" in message and "python/object/apply" in message


def test_alias_bomb_is_refused(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    path = _write(tmp_path, text="\n".join(lines) + "\n")
    message = _error(path)
    assert "expands to more than" in message


@pytest.mark.parametrize("text", ["- robots\n- mpc\n", "42\n", "just a string\n", ""])
def test_yaml_that_is_not_a_mapping(tmp_path, text):
    message = _error(_write(tmp_path, text=text))
    assert "must be a YAML mapping" in message


def test_scenario_file_locates_fields_for_later_errors(tmp_path):
    path = _write(tmp_path, text=PAPER_TEXT)
    file = read_scenario(path)
    error = file.error(("solver", "options"), "rejected")
    # solver.options is absent from paper.yaml: the error points at its section
    assert str(error) == f"{path}:{_line(path, 'solver:')}:1: solver.options: rejected"
    assert file.solver_problems() == []
    bad = _write(tmp_path, text=PAPER_TEXT.replace("name: sdn", "name: nosuch"), name="b.yaml")
    problems = read_scenario(bad).solver_problems()
    assert len(problems) == 1 and problems[0].location == "solver.name"
    assert problems[0].line == _line(bad, "name: nosuch") and "registered solvers" in str(
        problems[0].message
    )
    assert read_scenario(bad).solver_problems(override="osqp") == []


def test_a_valid_file_is_validated_once(monkeypatch):
    """read_scenario returns the model its check validated: the rules across sections (each
    robot's first QP, the reference over the run) run once for a valid file, not twice."""
    import formcli.scenario.problem_size as problem_size

    calls = []
    check = problem_size.conditioning_issues

    def counted(*args):
        calls.append(args)
        return check(*args)

    monkeypatch.setattr(problem_size, "conditioning_issues", counted)
    file = read_scenario(PAPER)
    assert len(calls) == 1
    assert file.scenario == Scenario.model_validate(file.located.data)
