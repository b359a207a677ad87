"""Tests of formcli.scenario.safety_checks: the warnings before a run."""

from __future__ import annotations

import json

import pytest
from cli_helpers import invoke
from paths import ROOT

from formcli.scenario import load_scenario

DOUBTFUL = {
    "name": "doubtful",
    "robots": [
        {"name": "leader", "initial_state": {"x": -3.0, "speed": 1.0}},
        {"name": "f1", "initial_state": {"x": -4.0, "y": 0.5, "speed": 1.0}},
        {"name": "f2", "initial_state": {"x": -4.0, "y": 0.6, "speed": 1.0}},
        {"name": "f3", "initial_state": {"x": -6.0, "y": 1.0, "speed": 1.0}},
    ],
    "formation": {
        "convention": "heading",
        "followers": [
            {"name": "f1", "leader": "leader", "distance": 1.0, "angle_deg": 150.0},
            {"name": "f2", "leader": "leader", "distance": 1.0, "angle_deg": 155.0},
            {"name": "f3", "leader": "f1", "distance": 2.0, "angle_deg": 180.0},
        ],
    },
    "leader_reference": {"type": "waypoints", "points": [[0, 0], [10, 0], [10, 10]]},
    "obstacles": [
        {"type": "circle", "center": [-6.0, 0.45], "radius": 0.2},
        {"type": "circle", "center": [10.0, 5.0], "radius": 0.5},
    ],
    "simulation": {"dt": 0.05, "duration": 20.0},
}
"""Every warning at once: f1's and f2's slots 0.09 m apart (bodies of 0.1 m), f1 and f2
starting 0.1 m apart (they overlap), a formation
2.9 m long behind a 90 deg corner without an arc, the leader 3 m from its path's start,
obstacles.0 on f3's slot at t = 0 (obstacles.1, on the leader's path later, is no warning)."""


def _warnings(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("warning:")]


def test_every_warning_at_once_with_its_location(write_scenario):
    path = write_scenario(DOUBTFUL)
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output
    assert "OK:" in result.output
    lines = _warnings(result.output)
    assert len(lines) == 5, result.output
    text = "\n".join(lines)
    assert "formation.followers.1: the slots of 'f1' and 'f2' are 0.0872 m apart" in text
    assert "robots.2.initial_state: robots 'f1' and 'f2' start 0.1 m apart, closer" in text
    assert "leader_reference.turn_radius: the path of 'leader' turns 90 deg at points.1" in text
    assert "robots.0.initial_state: root leader 'leader' starts 3 m from the start" in text
    assert "obstacles.0: covers the start of 'f3''s path" in text
    assert "obstacles.1" not in text  # on the path, but not at its start: avoided
    assert all(f"{path}:" in line for line in lines)  # each with its line and column
    run = invoke("run", path, "--out", path.with_suffix(".mcap"), "--steps", "2")
    assert run.exit_code == 0, run.output
    assert _warnings(run.output) == lines  # run warns the same before it runs


def test_a_formation_wider_than_its_arcs_is_warned(write_scenario):
    data = json.loads(json.dumps(DOUBTFUL))
    data["robots"] = [
        {"name": "leader", "initial_state": {"speed": 1.0}},
        {"name": "l", "initial_state": {"y": 2.0, "speed": 1.0}},
        {"name": "r", "initial_state": {"y": -2.0, "speed": 1.0}},
    ]
    data["formation"]["followers"] = [
        {"name": "l", "leader": "leader", "distance": 2.0, "angle_deg": 90.0},
        {"name": "r", "leader": "leader", "distance": 2.0, "angle_deg": -90.0},
    ]
    data["leader_reference"] = {
        "type": "waypoints",
        "points": [[0, 0], [10, 0], [10, 10]],
        "turn_radius": 1.5,
    }
    data["obstacles"] = []
    result = invoke("validate", write_scenario(data))
    assert result.exit_code == 0, result.output
    lines = _warnings(result.output)
    assert len(lines) == 1, result.output
    assert "leader_reference.turn_radius: the formation of 'leader' is 4 m wide" in lines[0]
    assert "raise turn_radius above 2 m" in lines[0]
    data["leader_reference"]["turn_radius"] = 4.0  # 2 * 4 > 4 m wide, and longer than 2 m
    assert _warnings(invoke("validate", write_scenario(data)).output) == []


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "scenarios").glob("*.yaml")))
def test_the_shipped_scenarios_have_no_safety_warning(name):
    scenario, _ = load_scenario(ROOT / "scenarios" / name)
    from formcli.scenario.safety_checks import safety_warnings

    assert safety_warnings(scenario) == []


def test_a_trail_column_behind_a_sharp_corner_is_not_warned(write_scenario):
    """Trail followers keep to the path at a corner (issue 21): no swing to warn of."""
    data = json.loads(json.dumps(DOUBTFUL))
    data["robots"] = [
        {"name": "leader", "initial_state": {"speed": 1.0}},
        {"name": "a", "initial_state": {"x": -1.5, "speed": 1.0}},
        {"name": "b", "initial_state": {"x": -3.0, "speed": 1.0}},
    ]
    data["formation"] = {
        "followers": [
            {"name": "a", "leader": "leader", "distance": 1.5, "angle_deg": 90.0},
            {"name": "b", "leader": "a", "distance": 1.5, "angle_deg": 90.0},
        ]
    }
    data["obstacles"] = []
    rigid = _warnings(invoke("validate", write_scenario(data)).output)
    assert len(rigid) == 1 and "swing outward" in rigid[0]
    for f in data["formation"]["followers"]:
        f["mode"] = "trail"
    assert _warnings(invoke("validate", write_scenario(data)).output) == []


def test_close_slots_are_the_same_pairs_by_all_pairs_and_by_the_tree(monkeypatch):
    """Small fleets measure every pair (no scipy import), large ones use the k-d tree: both
    find the same pairs, in the same order."""
    from types import SimpleNamespace

    import numpy as np

    from formcli.scenario import safety_checks

    rng = np.random.default_rng(3)
    robots = [
        SimpleNamespace(name=f"r{i}", radius=float(r))
        for i, r in enumerate(rng.uniform(0.05, 0.2, 150))
    ]
    place = {r.name: tuple(rng.uniform(0.0, 4.0, 2)) for r in robots}
    by_pairs = safety_checks._close_pairs(robots, place)
    monkeypatch.setattr(safety_checks, "ALL_PAIRS_UP_TO", 1)
    by_tree = safety_checks._close_pairs(robots, place)
    assert len(by_pairs) > 10 and by_pairs == by_tree


def test_robots_that_start_overlapping_are_warned_and_the_run_counts_the_collision(
    write_scenario,
):
    """Tried as a user: a follower placed 0.07 m from its leader (bodies of 0.1 m) validated
    with no word, and the run then reported a collision at t = 0. Now ``validate`` warns,
    located at the second robot's initial state; robots just clear of each other are not."""
    data = json.loads(json.dumps(DOUBTFUL))
    data.pop("obstacles")
    data["leader_reference"] = {"type": "line", "start": [-3.0, 0.0], "speed": 1.0}
    data["robots"][1]["initial_state"] = {"x": -3.05, "y": 0.05, "speed": 1.0}
    data["robots"][2]["initial_state"] = {"x": -4.0, "y": -0.5, "speed": 1.0}
    data["robots"][3]["initial_state"] = {"x": -4.0, "y": -0.25, "speed": 1.0}  # 0.25 m: clear
    path = write_scenario(data)
    result = invoke("validate", path)
    assert result.exit_code == 0, result.output
    overlaps = [line for line in _warnings(result.output) if ": robots '" in line]
    assert len(overlaps) == 1, result.output
    assert "robots.1.initial_state: robots 'leader' and 'f1' start 0.0707 m apart" in overlaps[0]
    assert "start them at least 0.2 m apart" in overlaps[0]
    run = invoke("run", path, "--out", path.with_suffix(".mcap"), "--steps", "2")
    assert run.exit_code == 0 and "COLLISION: leader and f1 overlap at t = 0.00 s" in run.output
