"""Tests of formcli.scenario: the paper's scenario file and the errors of invalid files."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from formcli.errors import ScenarioError, UserError
from formcli.scenario import Scenario, load_scenario
from formcli.trajectory import StraightQuadratic

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"
PAPER_DATA = yaml.safe_load(PAPER.read_text(encoding="utf-8"))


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


# -------------------------------------------------------------------------- errors


def _write(tmp_path, mutate=None, text=None, name="bad.yaml"):
    path = tmp_path / name
    if text is None:
        data = copy.deepcopy(PAPER_DATA)
        if mutate is not None:
            mutate(data)
        text = yaml.safe_dump(data)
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


def _set(section, key, value):
    def mutate(data):
        target = data
        for part in section:
            target = target[part]
        target[key] = value

    return mutate


PAPER_TEXT = PAPER.read_text(encoding="utf-8")

FIELD_CASES = {
    "unknown key, top level": (_set((), "solvr", {"name": "sdn"}), "solvr", "unknown key"),
    "unknown key, nested": (_set(("mpc",), "horizn", 5), "mpc.horizn", "unknown key"),
    "unknown key, in a list": (
        _set(("robots", 1), "colour", "red"),
        "robots.1.colour",
        "unknown key",
    ),
    "negative mass": (_set(("robots", 0), "mass", -1.0), "robots.0.mass", "greater than 0"),
    "zero radius": (_set(("robots", 2), "wheel_radius", 0.0), "robots.2.wheel_radius", "0"),
    "negative distance": (
        _set(("formation", "followers", 1), "distance", -2.1),
        "formation.followers.1.distance",
        "greater than 0",
    ),
    "wrong type": (_set(("mpc",), "horizon", "ten"), "mpc.horizon", "integer"),
    "zero horizon": (_set(("mpc",), "horizon", 0), "mpc.horizon", "greater than 0"),
    "bad convention": (_set(("formation",), "convention", "polar"), "formation.convention", ""),
    "bad reference type": (_set(("leader_reference",), "type", "spiral"), "leader_reference", ""),
    "missing robots": (lambda d: d.pop("robots"), "robots", "required field is missing"),
}


@pytest.mark.parametrize("case", sorted(FIELD_CASES))
def test_field_errors_name_the_field(tmp_path, case):
    mutate, location, words = FIELD_CASES[case]
    message = _error(_write(tmp_path, mutate))
    assert f"{location}:" in message
    assert words in message


@pytest.mark.parametrize(
    ("old", "new", "location"),
    [
        ("mass: 2.0 ", "mass: .nan ", "robots.0.mass"),
        ("curvature: 0.00625", "curvature: .inf", "leader_reference.straight_quadratic.curvature"),
        ("dt: 0.05 ", "dt: -.inf ", "simulation.dt"),
        ("speed_x: 1.0 ", "speed_x: .NaN ", "leader_reference.straight_quadratic.speed_x"),
        ("Q: [100.0, 500.0, 0.1]", "Q: [100.0, .inf, 0.1]", "mpc.Q.1"),
        ("{min: [-0.5, -0.5], max: [0.5, 0.5]}", "{min: [-0.5, -0.5], max: [.inf, 0.5]}", "mpc"),
    ],
)
def test_non_finite_numbers_are_rejected(tmp_path, old, new, location):
    assert old in PAPER_TEXT
    path = _write(tmp_path, text=PAPER_TEXT.replace(old, new, 1))
    message = _error(path)
    assert location in message
    assert "finite" in message


def test_control_horizon_longer_than_horizon(tmp_path):
    message = _error(_write(tmp_path, _set(("mpc",), "control_horizon", 30)))
    assert "mpc.control_horizon:" in message and "horizon" in message


@pytest.mark.parametrize("limits", ["torque_limits", "torque_increment_limits", "output_limits"])
def test_min_above_max(tmp_path, limits):
    size = 3 if limits == "output_limits" else 2
    bad = {"min": [0.0] * size, "max": [0.0] * size}
    bad["min"][-1] = 1.0
    message = _error(_write(tmp_path, _set(("mpc",), limits, bad)))
    assert "mpc" in message and limits in message and "min must be <= its max" in message


def test_limits_with_wrong_length(tmp_path):
    bad = {"min": [-1.0], "max": [1.0, 1.0]}
    message = _error(_write(tmp_path, _set(("mpc",), "torque_limits", bad)))
    assert "torque_limits" in message and "2 values" in message


def test_negative_Q_and_zero_R(tmp_path):
    message = _error(_write(tmp_path, _set(("mpc",), "R", [0.0, 0.1])))
    assert "mpc.R:" in message and "> 0" in message
    message = _error(_write(tmp_path, _set(("mpc",), "Q", [-1.0, 0.0, 0.0])))
    assert "mpc.Q:" in message and ">= 0" in message


def test_duplicate_robot_names(tmp_path):
    message = _error(_write(tmp_path, _set(("robots", 2), "name", "follower1")))
    assert "robot names must be unique" in message


def test_unknown_leader(tmp_path):
    message = _error(_write(tmp_path, _set(("formation", "followers", 0), "leader", "ghost")))
    assert "'ghost'" in message and "follower1" in message and "not a robot" in message


def test_follower_that_is_not_a_robot(tmp_path):
    def mutate(data):
        data["formation"]["followers"].append(
            {"name": "stranger", "leader": "leader", "distance": 1.0, "angle_deg": 0.0}
        )

    message = _error(_write(tmp_path, mutate))
    assert "'stranger'" in message and "not one of the robots" in message


def test_cycle(tmp_path):
    def mutate(data):
        data["formation"]["followers"][0]["leader"] = "follower2"
        data["formation"]["followers"][1]["leader"] = "follower1"

    message = _error(_write(tmp_path, mutate))
    assert "loops back" in message and "follower" in message


def test_self_follower_is_a_cycle(tmp_path):
    message = _error(_write(tmp_path, _set(("formation", "followers", 0), "leader", "follower1")))
    assert "loops back" in message and "'follower1'" in message


def test_everyone_a_follower_has_no_root(tmp_path):
    def mutate(data):
        data["formation"]["followers"].append(
            {"name": "leader", "leader": "follower1", "distance": 1.0, "angle_deg": 0.0}
        )

    message = _error(_write(tmp_path, mutate))
    assert "root leader" in message and "found 0" in message


def test_two_roots(tmp_path):
    message = _error(_write(tmp_path, lambda d: d["formation"]["followers"].pop()))
    assert "root leader" in message and "found 2" in message
    assert "leader" in message and "follower2" in message


def test_several_problems_are_all_reported(tmp_path):
    def mutate(data):
        data["robots"][0]["mass"] = -1.0
        data["mpc"]["horizn"] = 3

    message = _error(_write(tmp_path, mutate))
    assert "2 problems" in message
    assert "robots.0.mass" in message and "mpc.horizn" in message


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "missing.yaml"
    message = _error(path)
    assert "does not exist" in message


def test_directory_instead_of_file(tmp_path):
    message = _error(tmp_path)
    assert "cannot be read" in message


@pytest.mark.parametrize(
    "text", ["robots: [a, b\n  : ]: x\n", "mpc: {horizon: 3\n", "a: b: c\n", "\tkey: 1\n"]
)
def test_not_yaml(tmp_path, text):
    message = _error(_write(tmp_path, text=text))
    assert "not valid YAML" in message


@pytest.mark.parametrize("text", ["- robots\n- mpc\n", "42\n", "just a string\n", ""])
def test_yaml_that_is_not_a_mapping(tmp_path, text):
    message = _error(_write(tmp_path, text=text))
    assert "must be a YAML mapping" in message
