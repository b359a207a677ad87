"""Tests of formcli.verdict: when a formation counts as reached, and how run/inspect say it."""

from __future__ import annotations

import json
import math

import pytest
import yaml
from cli_helpers import invoke
from paths import PAPER, SCENARIOS

from formcli.log.reader import read_log
from formcli.verdict import FormationVerdict, Tolerance, VerdictTracker

TOL = Tolerance(distance_m=0.01, angle_deg=0.5, hold_s=1.0)


def _judge(errors: list[tuple[float, float]], dt: float = 0.25) -> FormationVerdict:
    tracker = VerdictTracker(["f"], TOL)
    for k, (d, a) in enumerate(errors):
        tracker.add(k * dt, "f", d, a)
    return tracker.verdict()


def test_settled_at_is_the_start_of_the_last_run_within_tolerance():
    verdict = _judge([(0.5, 0), (0.001, 0.1), (0.02, 0), (0.005, -0.4), (0.0, 0.2)] + [(0, 0)] * 4)
    f = verdict.robots["f"]
    assert f.settled_at_s == 0.75  # step 3: step 2 was outside (0.02 m)
    assert f.max_distance_error_after_m == 0.005
    assert f.max_angle_error_after_deg == 0.4
    assert verdict.end_s == 2.0
    assert verdict.reached  # held 1.25 s >= 1 s


def test_a_follower_that_settles_too_late_or_leaves_is_not_reached():
    late = _judge([(1.0, 0)] * 6 + [(0, 0)] * 3)  # settles at 1.5 s, ends at 2.0 s
    assert late.robots["f"].settled_at_s == 1.5 and not late.reached
    assert late.unsettled() == ["f"]
    assert "settled only at t = 1.50 s" in late.line()
    gone = _judge([(0, 0)] * 8 + [(0.0, 0.6)])  # leaves at the last step
    f = gone.robots["f"]
    assert (f.settled_at_s, f.max_distance_error_after_m, f.max_angle_error_after_deg) == (
        None,
        None,
        None,
    )
    # it had settled (2 s within tolerance from t = 0) and left it: the verdict keeps that
    assert f.first_settled_at_s == 0.0 and f.max_angle_error_after_first_settle_deg == 0.6
    assert not gone.reached
    assert "f (not within tolerance at the end)" in gone.line()


def test_a_run_shorter_than_hold_s_says_so():
    short = _judge([(0, 0)] * 3)  # within tolerance throughout, but ends at 0.5 s < 1 s
    assert not short.reached
    assert "the run is shorter than the hold time" in short.line()
    assert "shorter than the hold time" not in _judge([(1.0, 0)] * 6 + [(0, 0)] * 3).line()


def test_exactly_hold_s_counts_and_nan_is_outside():
    exact = _judge([(1, 0)] + [(0, 0)] * 5)  # settled at 0.25 s, end 1.25 s: held 1.0 s
    assert exact.reached
    nan = _judge([(0, 0)] * 5 + [(math.nan, 0)])
    assert not nan.reached and nan.robots["f"].settled_at_s is None


def test_every_follower_must_settle_and_json_round_trips():
    tracker = VerdictTracker(["a", "b"], TOL)
    for k in range(10):
        tracker.add(k * 0.5, "a", 0.0, 0.0)
        tracker.add(k * 0.5, "b", 0.0 if k < 9 else 0.5, 0.0)
    verdict = tracker.verdict()
    assert not verdict.reached and verdict.unsettled() == ["b"]
    data = json.loads(json.dumps(verdict.to_json()))
    assert set(data) == {
        "reached",
        "tolerance",
        "robots",
        "held",
        "run_status",
        "reason",
        "broken_after_settling",
    }
    assert (data["held"], data["run_status"]) == (False, "completed")
    assert data["reason"] == verdict.line().removeprefix("formation NOT reached: ")
    assert set(data["robots"]["a"]) == {
        "settled_at_s",
        "max_distance_error_after_m",
        "max_angle_error_after_deg",
        "first_settled_at_s",
        "max_distance_error_after_first_settle_m",
        "max_angle_error_after_first_settle_deg",
    }
    again = FormationVerdict.from_json(data, verdict.end_s)
    assert again == verdict


def _held_throughout(steps: int, status: str) -> FormationVerdict:
    tracker = VerdictTracker(["f"], TOL)
    for k in range(steps):
        tracker.add(k * 0.25, "f", 0.0, 0.0)
    return tracker.verdict(status=status)


def test_a_run_that_stopped_early_is_not_reached_even_when_it_held():
    aborted = _held_throughout(20, "aborted")  # within tolerance 4.75 s, hold_s 1 s
    assert aborted.held and not aborted.reached and not aborted.completed
    assert aborted.line() == (
        "formation NOT reached: the run aborted at t = 4.75 s; every follower was within "
        "0.01 m / 0.5 deg from t = 0.00 s until the abort"
    )
    data = json.loads(json.dumps(aborted.to_json()))
    assert (data["reached"], data["held"], data["run_status"]) == (False, True, "aborted")
    assert data["reason"] == aborted.reason() and "the run aborted" in data["reason"]
    assert FormationVerdict.from_json(data, aborted.end_s) == aborted
    interrupted = _held_throughout(20, "interrupted").line()
    assert "the run was interrupted at t = 4.75 s" in interrupted
    assert "until the interruption" in interrupted
    assert "log is unfinished" in _held_throughout(20, "unfinished").line()
    completed = _held_throughout(20, "completed")
    assert completed.reached and completed.reason() is None
    assert completed.line().startswith("formation reached")


def test_a_run_that_stopped_early_gets_no_hold_time_hint():
    # aborted at step 0: the run was meant to be longer, so "run longer" is no advice
    at_once = _held_throughout(1, "aborted")
    assert not at_once.reached and not at_once.held
    assert "shorter than the hold time" not in at_once.line()
    assert "the run aborted at t = 0.00 s" in at_once.line()
    assert "shorter than the hold time" in _held_throughout(1, "completed").line()
    tracker = VerdictTracker(["f", "g"], TOL)
    for k in range(4):
        tracker.add(k * 0.25, "f", 0.0, 0.0)
        tracker.add(k * 0.25, "g", 0.5, 0.0)
    line = tracker.verdict(status="aborted").line()
    assert line.endswith("not within 0.01 m / 0.5 deg at the abort: g")


def test_a_verdict_stored_before_run_status_existed_reads_as_completed():
    stored = {"reached": True, "tolerance": TOL.__dict__, "robots": {}}
    verdict = FormationVerdict.from_json(stored, 3.0)
    assert verdict.completed and verdict.held and verdict.reached


def test_a_run_without_followers_has_nothing_to_miss():
    verdict = VerdictTracker([], TOL).verdict(3.0)
    assert verdict.reached and verdict.robots == {}


@pytest.fixture
def unreachable(write_scenario, paper_data):
    """A follower 6 m off its slot with torques of +-0.05 N m for 4 s: it cannot get there."""
    data = paper_data
    data["simulation"]["duration"] = 4.0
    data["mpc"]["torque_limits"] = {"min": [-0.05, -0.05], "max": [0.05, 0.05]}
    for robot in data["robots"]:
        robot["initial_torque"] = [0.0, 0.0]
        if robot["name"] == "follower2":
            robot["initial_state"]["y"] -= 6.0
    return write_scenario(data)


def test_an_unreachable_formation_is_judged_not_reached(unreachable, tmp_path):
    out = tmp_path / "far.mcap"
    result = invoke("run", unreachable, "--out", out)
    assert result.exit_code == 0, result.output  # without --strict: as before
    assert "formation NOT reached: follower2" in result.output
    summary = json.loads(invoke("inspect", out, "--json").output)
    assert summary["formation"]["reached"] is False
    assert summary["formation"]["robots"]["follower2"]["settled_at_s"] is None
    # the run's own verdict, stored in the log, is the one inspect recomputes from the steps
    assert read_log(out).result.extra["formation"] == summary["formation"]
    strict = invoke("run", unreachable, "--out", out, "--force", "--strict")
    assert strict.exit_code == 4, strict.output
    assert "--strict" in strict.output and "Traceback" not in strict.output


def test_the_paper_formation_is_reached_and_strict_passes(tmp_path):
    out = tmp_path / "paper.mcap"
    result = invoke("run", PAPER, "--out", out, "--steps", "60", "--strict")
    assert result.exit_code == 0, result.output
    assert "formation reached" in result.output
    inspected = invoke("inspect", out)
    assert "formation reached" in inspected.output
    summary = json.loads(invoke("inspect", out, "--json").output)
    tolerance = yaml.safe_load(PAPER.read_text())["formation"].get("tolerance", {})
    assert summary["formation"]["tolerance"] == {**Tolerance().__dict__, **tolerance}
    # The followers start in their slots, but their start transient peaks at 0.49 deg, 2 %
    # under the 0.5 deg tolerance: whether they settle at 0.00 s is within rounding, so the
    # assertion is that they settled within the first 0.5 s (their errors there are far
    # below the tolerance), 0.45 s before the verdict's deadline of 0.95 s.
    for follower in ("follower1", "follower2"):
        assert summary["formation"]["robots"][follower]["settled_at_s"] <= 0.5


def test_a_scenario_tolerance_is_used_and_validated(write_scenario, paper_data, tmp_path):
    paper_data["formation"]["tolerance"] = {"distance_m": 1e-6, "angle_deg": 1e-4}
    out = tmp_path / "tight.mcap"
    result = invoke("run", write_scenario(paper_data), "--out", out, "--steps", "60")
    assert result.exit_code == 0, result.output
    assert "formation NOT reached" in result.output
    paper_data["formation"]["tolerance"] = {"distance_m": -1, "hold": 2}
    bad = invoke("validate", write_scenario(paper_data, "bad.yaml"))
    assert bad.exit_code == 2
    assert "formation.tolerance.distance_m" in bad.output
    assert "formation.tolerance.hold" in bad.output


def test_an_aborted_run_that_held_its_formation_reads_as_aborted_everywhere(
    write_scenario, tmp_path
):
    """The one follower starts in its slot and stays there until the SDN, held to one
    iteration, fails at the first corner: run, inspect, the API and a sweep's row say it
    was not reached (the run aborted), and how long it held."""
    import formcli
    from formcli.sweep.case import run_case

    data = {
        "name": "corner",
        "robots": [
            {"name": "leader", "initial_state": {"speed": 1.0}},
            {"name": "follower", "initial_state": {"x": -2.0, "speed": 1.0}},
        ],
        "formation": {
            "convention": "heading",
            "followers": [
                {"name": "follower", "leader": "leader", "distance": 2.0, "angle_deg": 180.0}
            ],
        },
        "leader_reference": {"type": "waypoints", "points": [[0, 0], [10, 0], [10, 10]]},
        "simulation": {"dt": 0.05, "duration": 20.0},
        "solver": {"options": {"max_iter": 1}},
    }
    out = tmp_path / "corner.mcap"
    result = invoke("run", write_scenario(data), "--out", out)
    assert result.exit_code == 3, result.output
    assert "formation reached" not in result.output
    assert "formation NOT reached: the run aborted at t = " in result.output
    assert "every follower was within 0.01 m / 0.5 deg from t = 0.00 s until the abort" in (
        result.output
    )
    summary = json.loads(invoke("inspect", out, "--json").output)
    assert summary["status"] == "aborted" and summary["steps"] < 400
    formation = summary["formation"]
    assert (formation["reached"], formation["held"]) == (False, True)
    assert formation["run_status"] == "aborted" and "the run aborted" in formation["reason"]
    assert read_log(out).result.extra["formation"] == formation  # the run's own verdict
    assert "formation NOT reached: the run aborted" in invoke("inspect", out).output
    with pytest.warns(RuntimeWarning, match="the run aborted"):
        run = formcli.run(data)
    assert run.verdict.to_json() == formation
    assert not run.verdict.reached and run.verdict.held
    row = run_case(0, data)
    assert row["status"] == "aborted" and row["formation_reached"] is False


def test_inspect_json_says_which_torques_are_at_their_limit_within_the_solver_tolerance(tmp_path):
    """paper-tight's limits of +-0.12 N m bind at the start: the applied torque may pass the
    limit by the solver's tolerance (0.5000000012936565 against 0.5 on one machine), and
    `at_torque_limit` says it is at the limit; the existing keys are unchanged."""
    from formcli.log.reader import LIMIT_TOLERANCE_NM

    out = tmp_path / "tight.mcap"
    assert (
        invoke("run", SCENARIOS / "paper-tight.yaml", "--out", out, "--steps", "60").exit_code == 0
    )
    summary = json.loads(invoke("inspect", out, "--json").output)
    hits = 0
    for robot in summary["robots"].values():
        assert set(robot) >= {"tau_r", "tau_l", "final_distance_error_m"}
        for key in ("tau_r", "tau_l"):
            low, high = robot[key]
            at_low, at_high = robot["at_torque_limit"][key]
            assert at_low == (abs(low + 0.12) <= LIMIT_TOLERANCE_NM)
            assert at_high == (abs(high - 0.12) <= LIMIT_TOLERANCE_NM)
            hits += at_low + at_high
    assert hits >= 1
    assert "-0.0000" not in invoke("inspect", out).output


def _scalar_verdicts(followers, steps, tol):
    """The rules of the module docstring, one follower and one step at a time (the tracker's
    arithmetic before it judged a step as arrays): (settled, max d, max a, first, first d,
    first a) per follower, None for not settled."""
    out = {}
    for f, name in enumerate(followers):
        settled = first = None
        d_max = a_max = d_first = a_first = 0.0
        for t, distance_errors, angle_errors in steps:
            d, a = abs(distance_errors[f]), abs(angle_errors[f])
            if first is not None:
                d_first, a_first = max(d_first, d), max(a_first, a)
            if not (d <= tol.distance_m and a <= tol.angle_deg):
                settled = None
                continue
            if settled is None:
                settled, d_max, a_max = t, d, a
            else:
                d_max, a_max = max(d_max, d), max(a_max, a)
            if first is None and t - settled + 1e-9 >= tol.hold_s:
                first, d_first, a_first = settled, d_max, a_max
        out[name] = (settled, d_max, a_max, first, d_first, a_first)
    return out


def test_a_step_judged_as_arrays_is_the_rules_judged_one_follower_at_a_time():
    """Random errors of 30 followers (some NaN, of a run that stops; many near the
    tolerance) over 60 steps: every follower's verdict as the scalar rules give it, from
    ``add_step`` with the records' fields and with their ``fleet`` arrays alike, and with
    the followers in the tracker's order (read as slices) or in another (as indices)."""
    import numpy as np

    from formcli.records import FleetArrays, RobotStep, SolveRecord, StepRecord, wrap

    rng = np.random.default_rng(7)
    names = [f"f{i}" for i in range(30)]
    solve = SolveRecord("solved", True, 1, 0.0, 0.0)
    by_fields = VerdictTracker(names, TOL)
    by_arrays = VerdictTracker(names, TOL)
    by_indices = VerdictTracker(names[::-1], TOL)
    steps = []
    for k in range(60):
        d = rng.normal(scale=0.01, size=30) * (k < 20 or rng.uniform() < 0.3)
        a = np.radians(rng.normal(scale=0.5, size=30))
        d[rng.uniform(size=30) < 0.02] = np.nan
        desired = rng.uniform(0.5, 2.0, 30)
        desired_angle = rng.uniform(-3.0, 3.0, 30)
        distance, angle = desired + d, desired_angle + a
        a = angle - desired_angle
        robots = tuple(
            RobotStep(n, np.zeros(5), np.zeros(2), np.zeros(3), distance[i], desired[i],
                      angle[i], desired_angle[i], solve)
            for i, n in enumerate(names)
        )  # fmt: skip
        arrays = FleetArrays.of(robots)
        t = k * 0.25
        by_fields.add_step(StepRecord(k, t, robots))
        by_arrays.add_step(StepRecord(k, t, robots, fleet=arrays))
        by_indices.add_step(StepRecord(k, t, robots, fleet=arrays))
        # (the errors as the tracker takes them: the rules below are exact, abs, max, <=)
        steps.append((t, (distance - desired).tolist(), np.degrees(wrap(a)).tolist()))
    expected = _scalar_verdicts(names, steps, TOL)
    settled = 0
    assert isinstance(by_arrays._order[2], slice)
    assert isinstance(by_indices._order[2], np.ndarray)
    for tracker in (by_fields, by_arrays, by_indices):
        verdict = tracker.verdict()
        for name, (s, d_max, a_max, first, d_first, a_first) in expected.items():
            v = verdict.robots[name]
            assert v.settled_at_s == s and v.first_settled_at_s == (
                first if first is not None else s
            )
            if s is not None:
                settled += 1
                assert v.max_distance_error_after_m == d_max
                assert v.max_angle_error_after_deg == a_max
            if first is not None:
                assert v.max_distance_error_after_first_settle_m == d_first
                assert v.max_angle_error_after_first_settle_deg == a_first
    assert 0 < settled < 3 * len(names)  # some settled, some not
    assert any(e[3] is not None for e in expected.values())  # some held once


def test_a_formation_held_by_every_follower_is_judged_as_the_rules_judge_it():
    """Every follower within tolerance for long after its first stay that lasted (the
    held formation's steps, judged in place on the tracker's views), errors that grow, then
    one follower that leaves and comes back: the scalar rules' verdict, and the held steps
    are most of the run."""
    import numpy as np

    from formcli.records import FleetArrays, RobotStep, SolveRecord, StepRecord, wrap

    rng = np.random.default_rng(11)
    names = [f"f{i}" for i in range(12)]
    solve = SolveRecord("solved", True, 1, 0.0, 0.0)
    tracker = VerdictTracker(names, TOL)
    steps, held = [], 0
    for k in range(400):
        d = rng.uniform(-1.0, 1.0, 12) * TOL.distance_m * min(0.9, 0.2 + k / 400)
        a = rng.uniform(-1.0, 1.0, 12) * TOL.angle_deg * 0.5
        if 250 <= k < 260:
            d[3] = 2 * TOL.distance_m  # f3 leaves, then comes back
        robots = tuple(
            RobotStep(n, np.zeros(5), np.zeros(2), np.zeros(3), 1.0 + d[i], 1.0,
                      np.radians(a[i]), 0.0, solve)
            for i, n in enumerate(names)
        )  # fmt: skip
        fleet = FleetArrays.of(robots)
        was_first = ~np.isnan(tracker._first)
        tracker.add_step(StepRecord(k, k * 0.05, robots, fleet=fleet))
        held += bool(was_first.all() and (np.abs(d) <= TOL.distance_m).all())
        angle = np.degrees(wrap(fleet.angle - fleet.desired_angle))
        steps.append((k * 0.05, (fleet.distance - fleet.desired_distance).tolist(), angle.tolist()))
    assert isinstance(tracker._order[2], slice)
    assert held > 250  # (the held formation's steps)
    verdict = tracker.verdict()
    for name, (s, d_max, a_max, first, d_first, a_first) in _scalar_verdicts(
        names, steps, TOL
    ).items():
        v = verdict.robots[name]
        assert (v.settled_at_s, v.first_settled_at_s) == (s, first)
        assert v.max_distance_error_after_m == d_max
        assert v.max_angle_error_after_deg == a_max
        assert v.max_distance_error_after_first_settle_m == d_first
        assert v.max_angle_error_after_first_settle_deg == a_first
    assert verdict.robots["f3"].settled_at_s > verdict.robots["f2"].settled_at_s


def test_steps_of_every_follower_at_once_judge_as_each_robot_step_alone():
    # add_steps (a log's block, a step of every robot at once) against add of each
    # robot-step, robot after robot as a log was read before: followers that settle, leave
    # and settle again, NaN errors, and a root leader among the names
    import numpy as np

    rng = np.random.default_rng(3)
    names = ("leader", "f1", "f2", "f3")
    steps = 200
    time_s = np.arange(steps) * 0.05
    scale = np.where(rng.random((steps, 4)) < 0.8, 0.002, 0.05)  # mostly within tolerance
    distance = rng.normal(0.0, 1.0, (steps, 4)) * scale
    angle = rng.normal(0.0, 1.0, (steps, 4)) * scale * 50.0
    distance[50:60, 2] = np.nan  # a run that stops measuring one follower for a while
    one, blocks = VerdictTracker(names[1:], TOL), VerdictTracker(names[1:], TOL)
    for j, name in enumerate(names):
        for s in range(steps):
            one.add(time_s[s], name, distance[s, j], angle[s, j])
    for start in range(0, steps, 64):
        block = slice(start, start + 64)
        blocks.add_steps(time_s[block], names, distance[block], angle[block])
    expected, got = one.verdict().to_json(), blocks.verdict().to_json()
    assert got == expected
    assert any(v["settled_at_s"] is not None for v in expected["robots"].values())
