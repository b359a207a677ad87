"""The gallery of formations that change (issue 21), each judged from its run's log.

Every figure is read back from the MCAP log that ``formcli.api.run`` writes (the positions,
references and the result metadata), with the measurements of
``benchmarks/bench_formations.py``, which prints the same goals as a table. The measured
values the thresholds are far from are in the comments and docs/FORMATIONS.md.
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


@pytest.fixture(scope="module")
def column4():
    return {mode: bench.measure(bench.column(mode)) for mode in ("rigid", "trail")}


def test_a_trail_column_stays_on_its_leaders_path_where_a_rigid_one_swings_out(column4):
    """Four robots 1.5 m apart on a left and a right corner of 90 deg, turn_radius 0. From
    10 s on, trail followers stay within 0.08 m of their leader's path (their radius is
    0.1 m); rigid ones are up to 0.9, 1.6 and 2.2 m off it, on the outside of the turns."""
    trail, rigid = column4["trail"], column4["rigid"]
    radius = 0.1
    assert max(trail["deviation"].values()) < radius
    assert min(rigid["deviation"].values()) > 5 * radius
    # (trail: measured -0.12 m/s and 1.0 rad/s; rigid reaches the speed limit's -0.2 m/s)
    assert trail["min_speed"] >= SPEED_MIN
    assert trail["max_omega"] <= 1.0 + OMEGA_SLACK
    # the rigid slots swing outward: before the first (left) turn, below the path (y < 0)
    xy = bench.positions(trail["run"]), bench.positions(rigid["run"])
    assert np.min(xy[0][:, 1:, 1]) > -radius * 1.5  # trail: the leader's own dip only
    assert np.min(xy[1][:, 1:, 1]) < -0.5  # rigid: measured -0.98 m and lower


@pytest.fixture(scope="module")
def wedge():
    return bench.measure(bench.gallery("line-to-wedge"), run=shipped_run("line-to-wedge"))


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
    run = wedge["run"]
    changes = run.log.result.extra["formation_changes"]
    assert changes[1]["assignment"] == {"b": "a", "a": "b", "c": "c"}  # no one crosses
    assert changes[0]["assignment"] == {"a": "a", "b": "b", "c": "c"}


def test_the_changes_are_events_of_the_log(tmp_path):
    from formcli import api

    data = bench.gallery("line-to-wedge")
    data["simulation"] = {"dt": 0.05, "duration": 20.5}
    path = tmp_path / "run.mcap"
    api.run(data, log=path)
    events = [d.message for d in decode_all(path) if d.topic == "/events"]
    mine = [e.message for e in events if e.name == "formation"]
    assert len(mine) == 2
    assert mine[0].startswith("formation at step 0") and "a -> a" in mine[0]
    assert mine[1].startswith("formation change to phase 1 at step 400 (t = 20.000 s")


def test_a_trail_column_of_eight_keeps_to_its_path(tmp_path):
    """Measured: every follower within 0.062 m of its leader's path from 10 s on."""
    m = bench.measure(bench.gallery("trail-column8"), run=shipped_run("trail-column8"))
    assert m["reached"]
    assert max(m["deviation"].values()) < 0.1  # the robots' radius
    assert m["min_speed"] >= SPEED_MIN and m["max_omega"] <= 1.0 + OMEGA_SLACK
    # the SDN's failures are not hidden: OSQP solved them, and the log counts each
    uses = m["run"].summary["solver_stats"]["policy_uses"]
    assert set(uses) <= {"fallback:osqp"}


def test_the_doorway_is_passed_in_a_column_and_the_wedge_reformed():
    """Measured: 0.49 m between a body and the wall at its closest, the last robot past the
    wall at t = 36.3 s and the wedge re-formed 11.7 s later; the column itself had settled
    only 1.65 s before the wedge's change (less than hold_s), and its phase says so."""
    data = bench.gallery("doorway")
    m = bench.measure(data, run=shipped_run("doorway"))
    assert m["reached"]
    assert m["closest"][1] > 0.0  # no two bodies overlap
    run = m["run"]
    clearance = bench.wall_clearance(run, data)
    assert clearance > 0.0
    phases = m["phases"]
    assert [p["phase"] for p in phases] == [0, 1, 2]
    assert phases[0]["settled"] and phases[2]["settled"]
    assert phases[1]["settle_time_s"] is not None  # every follower in the column by its end
    passed = bench.last_past(run, data)
    reformed = max(r["settled_at_s"] for r in phases[2]["robots"].values())
    assert reformed - passed <= 15.0
