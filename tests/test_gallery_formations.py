"""The gallery of formations that change (issue 21), each judged from its run's log.

Every figure is read back from the MCAP log that ``formcli.api.run`` writes (the positions,
references and the result metadata), with the measurements of
``benchmarks/bench_formations.py``, which prints the same goals as a table. The gallery's
files are judged on the runs the session makes once for every shipped scenario
(``shipped_runs``); what is not a shipped file (the rigid column, a short line-to-wedge
kept as a log for its events and its scene) runs here, once per module, at ``dt`` = 0.1 s
(half the steps; the default horizon follows ``dt`` as 3 s of steps) and only as long as
its assertions need. The measured values the thresholds are far from are in the comments
and docs/FORMATIONS.md.
"""

from __future__ import annotations

import numpy as np
import pytest
from log_records import decode_all
from paths import load_script
from shipped_runs import shipped_run

bench = load_script("benchmarks/bench_formations.py")

SPEED_MIN = -0.2  # m/s, no reversal below
OMEGA_SLACK = 1e-3  # rad/s: the turn-rate limit is a soft row (issue 20)
DT = 0.1  # s, the sample time of the runs made here (the files': 0.05 s)
RADIUS = 0.1  # m, every gallery robot's body radius


def gallery(stem: str, duration: float | None = None) -> dict:
    data = bench.gallery(stem)
    simulation = dict(data["simulation"], dt=DT)
    if duration is not None:
        simulation["duration"] = duration
    return data | {"simulation": simulation}


def shipped(stem: str) -> dict:
    """The measurements of the session's run of ``scenarios/STEM.yaml``."""
    data = bench.gallery(stem)
    return bench.measure(data, run=shipped_run(stem)) | {"data": data}


@pytest.fixture(scope="module")
def column8():
    """Measured: every follower within 0.062 m of its leader's path from 10 s on, lowest
    speed -0.12 m/s, |omega| at the 1 rad/s limit in the corners."""
    return shipped("trail-column8")


@pytest.fixture(scope="module")
def rigid4():
    """The same corners with rigid slots, four robots, to the end of the first corner."""
    data = bench.column("rigid", duration=26.0)
    data["simulation"]["dt"] = DT
    return bench.measure(data)


def test_a_trail_column_of_eight_keeps_to_its_path(column8):
    assert column8["reached"]
    assert max(column8["deviation"].values()) < RADIUS
    assert column8["min_speed"] >= SPEED_MIN
    assert column8["max_omega"] <= 1.0 + OMEGA_SLACK
    # the SDN's failures are not hidden: the file's fallback (OSQP) solved them, and the log
    # counts each use
    uses = column8["run"].summary["solver_stats"]["policy_uses"]
    assert set(uses) <= {"fallback:osqp"}


def test_rigid_slots_swing_out_of_the_path_a_trail_column_keeps(column8, rigid4):
    """Rigid followers 1.5 m apart are up to 0.9, 1.6 and 2.2 m off their leader's path, on
    the outside of the turns (below y = 0 before the first, left, turn); the trail
    column's lowest y is the leader's own dip."""
    assert min(rigid4["deviation"].values()) > 5 * RADIUS
    assert np.min(bench.positions(rigid4["run"])[:, 1:, 1]) < -0.5  # measured -0.98 m
    assert np.min(bench.positions(column8["run"])[:, 1:, 1]) > -1.5 * RADIUS


@pytest.fixture(scope="module")
def wedge():
    return shipped("line-to-wedge")


@pytest.fixture(scope="module")
def wedge_log(tmp_path_factory):
    """A short line-to-wedge (to 21 s, dt 0.1) kept as a log: the change at 20 s."""
    path = tmp_path_factory.mktemp("wedge") / "run.mcap"
    return bench.measure(gallery("line-to-wedge", duration=21.0), log=path) | {"log": path}


def test_line_to_wedge_reaches_its_new_slots_without_collision(wedge):
    """Measured: every follower 0.024 m from its slot 10 s after the change, the closest
    pair 1.3 m beyond the sum of the radii, the slots taken exactly the best assignment."""
    assert wedge["reached"]
    phases = wedge["phases"]
    assert [p["phase"] for p in phases] == [0, 1]
    assert phases[1]["start_s"] == pytest.approx(20.0)
    assert phases[1]["at"] == "time_s 20" and all(p["settled"] for p in phases)
    assert wedge["slot_error_after_10s"][0] < 0.05
    assert wedge["closest"][1] > 0.0  # gap beyond the sum of the radii
    ((taken, best),) = wedge["assignments"]
    assert taken <= 1.01 * best
    changes = wedge["run"].log.result.extra["formation_changes"]
    assert changes[1]["assignment"] == {"b": "a", "a": "b", "c": "c"}  # no one crosses
    assert changes[0]["assignment"] == {"a": "a", "b": "b", "c": "c"}


def test_the_changes_are_events_of_the_log(wedge_log):
    events = [d.message for d in decode_all(wedge_log["log"]) if d.topic == "/events"]
    mine = [e.message for e in events if e.name == "formation"]
    assert len(mine) == 2
    assert mine[0].startswith("formation at step 0") and "a -> a" in mine[0]
    assert mine[1].startswith("formation change to phase 1 at step 200 (t = 20.000 s")


def test_foxglove_labels_each_ghost_with_the_slot_it_took(wedge_log):
    """After the change the ghost of ``a`` (which took slot ``b``) says so, its link runs
    to the leader it follows."""
    scenes = [d for d in decode_all(wedge_log["log"]) if d.topic == "/scene"]
    last = {e.id: e for e in scenes[-1].message.entities}
    assert last["desired/a"].texts[0].text == "b -> leader"
    assert last["desired/c"].texts[0].text == "c -> leader"
    leader = wedge_log["run"].robots["leader"].state[-1, :2]
    end = last["link/a"].lines[0].points[1]
    assert (end.x, end.y) == pytest.approx(tuple(leader))


@pytest.fixture(scope="module")
def doorway():
    """Measured: the column settled 11.35 s after its change and the wedge 10.95 s after its
    own; the closest pair 0.37 m beyond the radii, every body 0.50 m from the wall at its
    closest; the last robot past the wall at t = 36.3 s and the wedge re-formed 11.65 s
    later; lowest speed +0.14 m/s, |omega| at most 0.86 rad/s."""
    return shipped("doorway")


def test_the_doorway_is_passed_in_a_column_and_the_wedge_reformed(doorway):
    assert doorway["reached"]
    phases = doorway["phases"]
    assert [p["phase"] for p in phases] == [0, 1, 2]
    assert [p["at"] for p in phases[1:]] == ["distance_m 3", "distance_m 18.5"]
    assert all(p["settled"] for p in phases)  # the column too, and each held for hold_s
    run, data = doorway["run"], doorway["data"]
    passed = bench.last_past(run, data)
    assert passed < phases[2]["start_s"]  # the wedge re-forms past the wall
    reformed = max(r["settled_at_s"] for r in phases[2]["robots"].values())
    assert reformed - passed <= 15.0


def test_the_doorway_has_no_collision_and_keeps_the_limits(doorway):
    assert doorway["closest"][1] > 0.0  # no two bodies overlap
    assert bench.wall_clearance(doorway["run"], doorway["data"]) > 0.0
    assert doorway["min_speed"] >= SPEED_MIN
    assert doorway["max_omega"] <= 1.0 + OMEGA_SLACK
    assert not doorway["run"].summary["solver_stats"]["policy_uses"]  # the SDN solved all
