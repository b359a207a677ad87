"""The gallery of scenarios/: each formation forms and holds with the default controller.

Every gallery file gives robots, formation, leader reference and simulation only (no ``mpc``
section). Each is run in full, with its own duration, and must be judged reached by the
verdict (every follower within 0.01 m and 0.5 deg of its slot at least 2 s before the end),
every QP solved, no robot spinning (|omega| <= 1 rad/s) or reversing (speed >= -0.2 m/s)
at any step, and the torques within the default limits. ``grid100-curve`` (101 robots) is
the slowest, about a third of this file's time. Two of them also form at coarser sample
times, the default horizon following dt.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pytest
import yaml
from paths import SCENARIOS, load_script
from shipped_runs import shipped_scenario, shipped_steps

from formcli.loop.closed_loop import ClosedLoop
from formcli.records import StepRecord
from formcli.scenario import Scenario
from formcli.verdict import VerdictTracker

GALLERY = ("offslot", "column6", "diamond-circle", "v7-waypoints", "grid100-curve")
OMEGA_MAX = 1.0  # rad/s
SPEED_MIN = -0.2  # m/s
TORQUE_MAX = 0.5  # N m, the default limits
# The SDN meets the torque rows to its tolerance (1e-9 absolute and relative on the
# residual), so an applied torque may exceed its limit by a few 1e-9 N m.
TORQUE_SLACK = 1e-8  # N m
#: A verdict asserted here lies far from its tolerance, not within rounding of it (another
#: CPU's last bits move a slowly converging error by ~10 %): a case judged reached stays
#: within this share of the tolerance over its last ``hold_s`` and settles at least this
#: share of ``hold_s`` before it must; a case judged not reached leaves the tolerance by
#: more than its inverse.
MARGIN = 0.7


def judge(scenario: Scenario, steps: Iterable[StepRecord] | None = None) -> dict:
    """Run ``scenario`` to its end (or judge its ``steps``, already run): the verdict, the
    peaks, whether every QP converged, and ``tail``: the largest formation error over the
    run's last ``hold_s`` as a share of the tolerance (the larger of distance and angle, over
    every follower; 1 is the threshold)."""
    if steps is None:
        steps = ClosedLoop(scenario).run()
    followers = [f.name for f in scenario.formation.followers]
    tolerance = scenario.formation.tolerance.to_tolerance()
    tracker = VerdictTracker(followers, tolerance)
    omega = torque = 0.0
    speed = np.inf
    converged = True
    end = 0.0
    errors = []  # per step: the largest share of the tolerance over the followers
    for record in steps:
        tracker.add_step(record)
        shares = [
            max(
                abs(r.distance_error) / tolerance.distance_m,
                abs(np.degrees(r.angle_error)) / tolerance.angle_deg,
            )
            for r in record.robots
            if r.name in followers
        ]
        errors.append((record.time, max(shares, default=0.0)))
        states = np.array([r.state for r in record.robots])
        omega = max(omega, float(np.max(np.abs(states[:, 4]))))
        speed = min(speed, float(np.min(states[:, 3])))
        torque = max(torque, max(float(np.max(np.abs(r.torque))) for r in record.robots))
        converged = converged and all(r.solve.converged for r in record.robots)
        end = record.time
    start = end - tolerance.hold_s
    return {
        "verdict": tracker.verdict(end),
        "tail": max((share for t, share in errors if t >= start - 1e-9), default=0.0),
        "hold_s": tolerance.hold_s,
        "end": end,
        "omega": omega,
        "speed": speed,
        "torque": torque,
        "converged": converged,
    }


def assert_formed(outcome: dict) -> None:
    """Reached with a margin (:data:`MARGIN`), every QP converged, no spinning or reversing,
    the default torque limits."""
    verdict = outcome["verdict"]
    assert verdict.reached, verdict.line()
    assert outcome["tail"] <= MARGIN, outcome  # within tolerance, not just within it
    latest = max((f.settled_at_s for f in verdict.robots.values()), default=0.0)
    deadline = outcome["end"] - outcome["hold_s"]
    assert latest <= deadline - (1 - MARGIN) * outcome["hold_s"], outcome
    assert outcome["converged"]
    assert outcome["omega"] <= OMEGA_MAX, outcome
    assert outcome["speed"] >= SPEED_MIN, outcome
    assert outcome["torque"] <= TORQUE_MAX + TORQUE_SLACK, outcome


@pytest.mark.parametrize("name", GALLERY)
def test_gallery_scenario_forms_with_the_defaults(name):
    path = SCENARIOS / f"{name}.yaml"
    assert "mpc" not in yaml.safe_load(path.read_text(encoding="utf-8"))
    assert_formed(judge(shipped_scenario(name), shipped_steps(name)))


def test_an_unreachable_formation_is_not_reached_with_the_defaults():
    """A follower 6 m off its slot with torques of +-0.05 N m for 4 s cannot get there, and
    the verdict says so (the default controller, not only the paper's)."""
    data = yaml.safe_load((SCENARIOS / "offslot.yaml").read_text(encoding="utf-8"))
    data["simulation"]["duration"] = 4.0
    data["mpc"] = {"torque_limits": {"min": [-0.05, -0.05], "max": [0.05, 0.05]}}
    for robot in data["robots"]:
        if robot["name"] == "follower2":
            robot["initial_state"] = {"x": -0.6, "y": -8.01, "speed": 0.85}
    outcome = judge(Scenario.model_validate(data))
    verdict = outcome["verdict"]
    assert not verdict.reached
    assert outcome["tail"] > 1 / MARGIN, outcome
    assert "follower2" in verdict.unsettled()
    assert verdict.robots["follower2"].settled_at_s is None
    assert outcome["torque"] <= 0.05 + TORQUE_SLACK


#: Starts off the slot as (along, across, heading, speed): m ahead of the slot, m to its
#: left, deg, m/s; the leader at 1 m/s (``examples/gallery.py``'s ``off_slot``).
OFF_SLOT_STARTS = [
    (1.0, 0.0, 0.0, 1.0),
    (-1.0, 0.0, 0.0, 1.0),
    (1.0, 0.0, 25.0, 0.3),
    (0.0, 1.0, 25.0, 0.3),
    (0.0, -1.0, -25.0, 2.0),
    (0.7, 0.7, -25.0, 1.0),
    (-0.7, -0.7, 25.0, 0.6),
]


@pytest.fixture(scope="module")
def gallery():
    return load_script("examples/gallery.py")


@pytest.mark.parametrize(("along", "across", "heading", "speed"), OFF_SLOT_STARTS)
def test_a_follower_off_its_slot_forms_with_the_defaults(gallery, along, across, heading, speed):
    """Up to 1 m and 25 deg off its slot and at other speeds, on the paper's curve: reached,
    without spinning or reversing."""
    data = gallery.off_slot(along, across, heading, speed)
    assert_formed(judge(Scenario.model_validate(data)))


def test_a_column_off_its_slots_forms_with_the_defaults(gallery):
    """Seven robots, every follower 0.2 m behind and 0.3 m beside its slot."""
    assert_formed(judge(Scenario.model_validate(gallery.off_slot_column())))


@pytest.mark.parametrize("dt", [0.1, 0.2, 0.5])
@pytest.mark.parametrize("case", ["offslot", "pair"])
def test_the_defaults_form_at_other_sample_times(gallery, case, dt):
    """The default horizon is 3 s of steps of dt (30, 15, 6 steps), as tuned at 0.05 s:
    ``offslot`` and a follower 2 m behind and 0.5 m beside its slot form."""
    scenario = gallery.at_dt(gallery.SAMPLE_TIME_CASES[case](), dt)
    assert scenario.mpc.horizon == round(3.0 / dt)
    assert_formed(judge(scenario))


def test_a_horizon_set_in_steps_keeps_them_at_another_dt(gallery):
    """60 steps set in the file are 30 s at dt = 0.5 s (a 40 s run): offslot is not reached,
    far from the tolerance, its followers spinning (what the default did before it followed
    dt). At dt = 0.2 s the same 60 steps give an outcome that depends on the CPU's rounding
    (docs/FORMATIONS.md, "Other sample times"), so that case is not asserted either way."""
    offslot = gallery.SAMPLE_TIME_CASES["offslot"]()
    offslot["simulation"]["duration"] = 40.0
    scenario = gallery.at_dt(offslot, 0.5, {"horizon": 60})
    assert scenario.mpc.horizon == 60
    outcome = judge(scenario)
    assert not outcome["verdict"].reached
    assert outcome["tail"] > 1 / MARGIN, outcome
    # spinning, nowhere near its slot: over the 1 rad/s turn-rate limit, whose soft rows
    # (issue 20) hold it to 1.78 rad/s at this dt (measured; 2 rad/s and more before them)
    assert outcome["omega"] > 1.5 * OMEGA_MAX, outcome
