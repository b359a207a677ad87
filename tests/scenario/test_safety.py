"""Tests of the safety fields of a scenario: bodies, limits, obstacles, several root leaders
and the goal reference (formcli.scenario: models, obstacles, trajectory.Goal)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from formcli.scenario import load_scenario
from formcli.scenario.models import Scenario
from formcli.scenario.obstacles import CircleObstacle, MovingCircle, Polygon, Wall
from formcli.scenario.trajectory import Goal, peak_speed

from .test_scenario import PAPER_DATA, _assert_at, _error, _line, _write


def _scenario(**changes) -> Scenario:
    data = copy.deepcopy(PAPER_DATA)
    data.update(changes)
    return Scenario.model_validate(data)


def test_defaults_fit_the_default_robot_and_the_paper():
    scenario = _scenario()
    for robot in scenario.robots:
        assert robot.radius == 0.1  # wheels of radius 0.05 m, 0.05 m from the centre
        assert robot.speed_limits == (-0.2, 2.0)
        assert robot.turn_rate_limit == 1.0
        assert robot.reference is None
    safety = scenario.safety
    assert safety.avoid_robots and safety.avoid_obstacles
    assert safety.margin_m == 0.1 and safety.penalty > 0
    # default neighbour radius: both robots at top speed over the look-ahead, plus bodies
    expected = 2 * 2.0 * safety.lookahead_s + 0.2 + 0.1
    assert safety.neighbour_radius(scenario.robots) == pytest.approx(expected)
    assert scenario.obstacles == []
    # the paper's leader reference stays well inside the default speed limit
    peak, _ = peak_speed(scenario.reference_of("leader"), 20.0, 0.05)
    assert 1.0 < peak < 1.1


def test_reference_faster_than_the_speed_limit(tmp_path):
    def mutate(data):
        data["robots"][0]["speed_limits"] = [-0.2, 0.9]

    path = _write(tmp_path, mutate)
    message = _error(path)
    _assert_at(message, path, "leader_reference", _line(path, "leader_reference:"))
    assert "faster than its speed limit robots.0.speed_limits max = 0.9" in message


def test_speed_limits_must_allow_stopping(tmp_path):
    path = _write(tmp_path, lambda d: d["robots"][1].update(speed_limits=[0.1, 2.0]))
    message = _error(path)
    assert "robots.1.speed_limits.0:" in message and "able to stop" in message


def test_non_convex_polygon_is_located(tmp_path):
    arrow = [[10, 10], [12, 10], [11, 10.5], [12, 11], [10, 11]]

    def mutate(data):
        data["obstacles"] = [{"type": "polygon", "points": arrow}]

    path = _write(tmp_path, mutate)
    message = _error(path)
    assert "obstacles.0.polygon.points:" in message or "obstacles.0.points:" in message
    assert "not convex" in message and "point 2" in message


def test_robot_starting_inside_an_obstacle(tmp_path):
    def mutate(data):
        data["obstacles"] = [
            {"type": "circle", "center": [0.3, 0.0], "radius": 0.25},
            {"type": "wall", "points": [[-2, -2.2], [2, -2.2]], "thickness": 0.2},
        ]

    path = _write(tmp_path, mutate)
    message = _error(path)
    assert "robots.0.initial_state:" in message and "obstacles.0 (circle)" in message
    assert "robots.2.initial_state:" in message and "obstacles.1 (wall)" in message


def test_two_groups_each_with_its_own_reference():
    data = copy.deepcopy(PAPER_DATA)
    data["formation"]["followers"].pop()  # follower2 becomes a root leader
    data["robots"][2]["reference"] = {"type": "goal", "point": [5.0, -2.01], "speed": 0.5}
    scenario = Scenario.model_validate(data)
    assert scenario.roots == ["leader", "follower2"]
    goal = scenario.reference_of("follower2")
    assert isinstance(goal, Goal) and goal.start == (-0.6, -2.01)
    poses = goal.poses(np.array([0.0, 1.0, 100.0]))
    np.testing.assert_allclose(poses[:, :2], [[-0.6, -2.01], [-0.1, -2.01], [5.0, -2.01]])
    assert np.all(poses[:, 2] == 0.0)
    assert scenario.reference_of("leader") is scenario.leader_reference


def test_two_roots_on_one_reference_is_an_error(tmp_path):
    path = _write(tmp_path, lambda d: d["formation"]["followers"].pop())
    message = _error(path)
    assert "at most one root leader" in message and "own robots[].reference" in message


def test_a_follower_has_no_reference_of_its_own(tmp_path):
    def mutate(data):
        data["robots"][1]["reference"] = {"type": "line", "speed": 1.0}

    path = _write(tmp_path, mutate)
    message = _error(path)
    assert "robots.1.reference:" in message and "tracks its slot" in message


def test_lookahead_is_at_most_the_horizon():
    safety = _scenario().safety
    assert safety.lookahead_steps(20, 0.05) == 20  # the paper's 1 s horizon, looked at whole
    assert safety.lookahead_steps(60, 0.05) == 40


def test_obstacle_distances_and_normals():
    points = np.array([[3.0, 0.0], [0.0, 0.5], [5.0, 5.0]])
    t = np.array([0.0, 0.0, 2.0])
    d, n = CircleObstacle(type="circle", center=(0.0, 0.0), radius=1.0).distance_and_normal(
        points, t
    )
    np.testing.assert_allclose(d, [2.0, -0.5, np.hypot(5, 5) - 1])
    np.testing.assert_allclose(n[0], [1.0, 0.0])
    moving = MovingCircle(type="moving_circle", center=(0, 0), radius=1.0, velocity=(1.0, 0.0))
    d, _ = moving.distance_and_normal(points, t)
    np.testing.assert_allclose(d[2], np.hypot(3, 5) - 1)
    square = Polygon(type="polygon", points=[(0, 0), (0, 1), (1, 1), (1, 0)])  # clockwise
    d, n = square.distance_and_normal(np.array([[2.0, 0.5], [0.5, 0.9], [2.0, 2.0]]), t)
    np.testing.assert_allclose(d, [1.0, -0.1, np.sqrt(2)])
    np.testing.assert_allclose(n[:2], [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)
    wall = Wall(type="wall", points=[(0, 0), (4, 0)], thickness=0.2)
    d, n = wall.distance_and_normal(np.array([[2.0, 1.0], [5.0, 0.0]]), t[:2])
    np.testing.assert_allclose(d, [0.9, 0.9])
    np.testing.assert_allclose(n, [[0.0, 1.0], [1.0, 0.0]])


def test_schema_holds_the_new_fields():
    scenario, _ = load_scenario(_write_obstacles())
    assert len(scenario.obstacles) == 4
    data = scenario.file_data()
    assert yaml.safe_load(yaml.safe_dump(data))["obstacles"][1]["type"] == "polygon"


def _write_obstacles():
    import tempfile
    from pathlib import Path

    data = copy.deepcopy(PAPER_DATA)
    data["obstacles"] = [
        {"type": "circle", "center": [10.0, 0.0], "radius": 0.3},
        {"type": "polygon", "points": [[15, 1], [16, 1], [16, 2]]},
        {"type": "wall", "points": [[20, 3], [20, 5]], "thickness": 0.1},
        {"type": "moving_circle", "center": [8, 5], "radius": 0.2, "velocity": [0, -0.5]},
    ]
    path = Path(tempfile.mkdtemp()) / "obstacles.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path
