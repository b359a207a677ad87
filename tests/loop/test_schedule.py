"""Formations that change (issue 21): the schedule's phases and triggers, the optimal slot
assignment (formcli.loop.schedule), their rules at validation (formcli.scenario.checks),
and the closed loop that follows them (events, records' phases)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scenario.test_scenario import _error, _write

from formcli.loop.closed_loop import ClosedLoop
from formcli.loop.schedule import Schedule, optimal_assignment, slot_positions
from formcli.scenario.models import Follower, Scenario

LINE = {
    "name": "line",
    "robots": [
        {"name": "leader", "initial_state": {"speed": 0.5}},
        {"name": "a", "initial_state": {"y": 1.5, "speed": 0.5}},
        {"name": "b", "initial_state": {"y": -1.5, "speed": 0.5}},
    ],
    "formation": {
        "followers": [
            {"name": "a", "leader": "leader", "distance": 1.5, "angle_deg": 0.0},
            {"name": "b", "leader": "leader", "distance": 1.5, "angle_deg": 180.0},
        ]
    },
    "leader_reference": {"type": "line", "speed": 0.5},
    "simulation": {"dt": 0.05, "duration": 2.0},
}
#: The wings swapped: a, on the left, is named for the right-hand slot.
SWAPPED = [
    {"name": "a", "leader": "leader", "distance": 1.5, "angle_deg": 135.0},
    {"name": "b", "leader": "leader", "distance": 1.5, "angle_deg": 45.0},
]


def _line(**formation) -> Scenario:
    data = copy.deepcopy(LINE)
    data["formation"].update(formation)
    return Scenario.model_validate(data)


def test_optimal_assignment_takes_the_nearest_slots():
    followers = [Follower.model_validate(f) for f in SWAPPED]
    states = {"leader": np.zeros(3), "a": np.array([0.0, 1.5, 0]), "b": np.array([0.0, -1.5, 0])}
    slots = slot_positions(followers, states, "lateral")
    np.testing.assert_allclose(slots["a"][:2], [-1.5 / 2**0.5, -1.5 / 2**0.5], atol=1e-12)
    # the slot named a (right, behind) goes to b, and the one named b to a
    assert optimal_assignment(followers, states, "lateral") == {"a": "b", "b": "a"}


def test_a_chain_slot_follows_the_robot_that_takes_its_leader_slot():
    chain = [
        {"name": "a", "leader": "leader", "distance": 1.0, "angle_deg": 90.0},
        {"name": "b", "leader": "a", "distance": 1.0, "angle_deg": 90.0},
    ]
    scenario = _line(assign="optimal", schedule=[{"at": {"time_s": 0.0}, "followers": chain}])
    schedule = Schedule(scenario)
    states = {"leader": np.zeros(3), "a": np.array([-2.0, 0.1, 0]), "b": np.array([-1.0, 0, 0])}
    schedule.start(states)
    assert schedule.due(0, 0.05, np.zeros(2))
    slots = {s.name: s for s in schedule.advance(0, 0.05, states)}
    assert slots["b"].leader == "leader" and slots["a"].leader == "b"
    assert schedule.changes[-1].assignment == {"a": "b", "b": "a"}


@pytest.mark.parametrize(
    ("at", "step"),
    [({"time_s": 0.5}, 10), ({"distance_m": 0.31}, 13), ({"waypoint": 1}, 40)],
)
def test_each_trigger_begins_its_phase_at_its_step(at, step):
    data = copy.deepcopy(LINE)
    data["formation"]["schedule"] = [{"at": at, "followers": SWAPPED}]
    if "waypoint" in at:  # 2 m at 1 m/s: t = 2 s
        data["leader_reference"] = {"type": "waypoints", "points": [[0, 0], [2, 0], [2, 2]]}
        data["robots"][0]["initial_state"]["speed"] = 1.0
    data["simulation"]["duration"] = 2.5
    loop = ClosedLoop(Scenario.model_validate(data))
    records = list(loop.run())
    phases = [r.phase for r in records]
    assert phases.index(1) == step
    events = [(r.index, e) for r in records for e in r.events]
    assert len(events) == 1 and events[0][0] == step
    assert "formation change to phase 1" in events[0][1]
    # the records' desired geometry is the new slots' from that step on
    b = [next(x for x in r.robots if x.name == "b") for r in records]
    assert b[step - 1].desired_angle == pytest.approx(np.pi)
    assert b[step].desired_angle == pytest.approx(np.deg2rad(45.0))


def test_a_run_without_changes_has_no_events_nor_phases():
    loop = ClosedLoop(_line())
    assert not loop.schedule.changes_formation
    records = list(loop.run(5))
    assert all(r.events == () and r.phase == 0 for r in records)


def test_optimal_assignment_at_the_start_is_an_event_of_step_0():
    loop = ClosedLoop(_line(assign="optimal", followers=SWAPPED))
    first = loop.step()
    assert len(first.events) == 1 and "a -> b" in first.events[0]
    assert {a.name: a.leader for a in loop.agents}["a"] == "leader"
    b = next(x for x in first.robots if x.name == "a")
    assert b.desired_angle == pytest.approx(np.deg2rad(45.0))  # a took the slot named b


def test_a_trail_slot_ahead_of_its_leader_is_refused(tmp_path):
    def mutate(data):
        data["formation"]["followers"][0].update(mode="trail", angle_deg=-60.0)

    message = _error(_write(tmp_path, mutate))
    assert "formation.followers.0.angle_deg" in message and "ahead of its leader" in message


def test_a_schedule_entry_is_a_whole_formation_of_the_same_followers(tmp_path):
    def mutate(data):
        followers = data["formation"]["followers"]
        data["formation"]["schedule"] = [
            {"at": {"time_s": 1.0}, "followers": followers[:1]},
            {"at": {"waypoint": 2}, "followers": followers},
        ]

    message = _error(_write(tmp_path, mutate))
    assert "formation.schedule.0.followers" in message and "every phase has the same" in message
    assert "formation.schedule.1.at.waypoint" in message and "waypoints reference" in message


def test_a_change_has_one_trigger(tmp_path):
    def mutate(data):
        followers = data["formation"]["followers"]
        data["formation"]["schedule"] = [
            {"at": {"time_s": 1.0, "distance_m": 2.0}, "followers": followers}
        ]

    message = _error(_write(tmp_path, mutate))
    assert "formation.schedule.0.at" in message and "exactly one of" in message
