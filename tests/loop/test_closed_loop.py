"""The closed formation loop on the shipped paper scenario."""

from __future__ import annotations

import numpy as np
import pytest
from paths import PAPER, SCENARIOS
from shipped_runs import LOGGED, shipped_run, shipped_scenario, shipped_steps

from formcli.errors import SolverFailed
from formcli.loop.closed_loop import ClosedLoop
from formcli.model import formation
from formcli.model.mpc import nominal_increments
from formcli.scenario import Scenario, load_scenario


@pytest.fixture(scope="module")
def paper_run() -> list:
    return list(shipped_steps("paper"))


def test_paper_run_with_sdn_converges_on_every_qp_and_keeps_the_formation(paper_run):
    assert len(paper_run) == 400
    statuses = {r.solve.status for step in paper_run for r in step.robots}
    assert statuses == {"solved"}
    assert all(r.solve.converged for step in paper_run for r in step.robots)
    final = {r.name: r for r in paper_run[-1].robots}
    for name in ("follower1", "follower2"):
        assert abs(final[name].distance_error) < 0.05
        assert abs(np.degrees(final[name].angle_error)) < 2.0


def test_paper_run_torques_stay_in_the_papers_magnitudes(paper_run):
    torques = np.array([[r.torque for r in step.robots] for step in paper_run])
    # the paper reports |tau| <= 0.23 N m; formcli's peak is 0.268 N m: within a factor of 2
    # of the paper's, both bounds far from it
    assert 0.23 / 2 < np.max(np.abs(torques)) < 0.23 * 2


def test_leader_tracks_its_reference(paper_run):
    errors = [
        np.hypot(*(step.robots[0].state[:2] - step.robots[0].reference[:2]))
        for step in paper_run[100:]
    ]
    assert max(errors) < 0.01


def test_same_scenario_and_solver_give_the_same_trajectory():
    scenario, _ = load_scenario(PAPER)
    runs = [list(ClosedLoop(scenario).run(30)) for _ in range(2)]
    for a, b in zip(*runs, strict=True):
        for ra, rb in zip(a.robots, b.robots, strict=True):
            np.testing.assert_array_equal(ra.state, rb.state)
            np.testing.assert_array_equal(ra.torque, rb.torque)


def test_sdn_and_osqp_drive_the_loop_to_the_same_place():
    scenario, _ = load_scenario(PAPER)
    sdn = list(ClosedLoop(scenario, solver="sdn").run(60))
    osqp = list(ClosedLoop(scenario, solver="osqp").run(60))
    for a, b in zip(sdn[-1].robots, osqp[-1].robots, strict=True):
        np.testing.assert_allclose(a.state, b.state, atol=1e-5)


def test_active_torque_limits_are_respected(paper_data):
    paper_data["mpc"]["torque_limits"] = {"min": [-0.05, -0.05], "max": [0.05, 0.05]}
    paper_data["robots"][0]["initial_state"]["speed"] = 0.5  # must accelerate: limits bind
    scenario = Scenario.model_validate(paper_data)
    steps = list(ClosedLoop(scenario).run(40))
    torques = np.array([[r.torque for r in s.robots] for s in steps])
    assert np.max(np.abs(torques)) <= 0.05 + 1e-7
    assert np.isclose(np.max(torques), 0.05, atol=1e-6)  # the limit was reached
    assert all(r.solve.converged for s in steps for r in s.robots)


def test_hold_linearisation_runs_the_paper_path(paper_data):
    paper_data["mpc"]["linearise"] = "hold"
    scenario = Scenario.model_validate(paper_data)
    steps = list(ClosedLoop(scenario).run(100))
    assert all(r.solve.converged for s in steps for r in s.robots)
    leader = steps[-1].robots[0]
    assert np.hypot(*(leader.state[:2] - leader.reference[:2])) < 0.05


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_scenario_validates_and_runs(path):
    """Each shipped scenario in full (paper and paper-tight 400 steps, grid100 200): every
    QP converged, every follower in its slot at the end. The runs are shared with the
    galleries' tests (``shipped_runs``): those judged from their log run through
    ``formcli.run``, the others through ``ClosedLoop``."""
    scenario = shipped_scenario(path.stem)
    followers = {f.name for f in scenario.formation.followers}
    if path.stem in LOGGED:
        run = shipped_run(path.stem)
        assert run.steps == scenario.simulation.steps
        assert all(r.converged.all() for r in run.robots.values())
        final = run.final_errors()
        assert set(final) == followers
        errors = [(name, d, a) for name, (d, a) in final.items()]
    else:
        steps = shipped_steps(path.stem)
        assert len(steps) == scenario.simulation.steps
        assert all(r.solve.converged for s in steps for r in s.robots)
        last = [r for r in steps[-1].robots if r.name in followers]
        assert len(last) == len(followers)
        errors = [(r.name, r.distance_error, np.degrees(r.angle_error)) for r in last]
    for name, distance, angle in errors:  # paper: 1.8e-5 m, 6.9e-4 deg
        assert abs(distance) < 0.05, name
        assert abs(angle) < 2.0, name


def test_tight_paper_scenario_keeps_its_binding_limits():
    scenario, _ = load_scenario(SCENARIOS / "paper-tight.yaml")
    steps = list(ClosedLoop(scenario).run(60))
    torques = np.array([[r.torque for r in s.robots] for s in steps])
    assert np.max(np.abs(torques)) <= 0.12 + 1e-7
    assert np.isclose(np.max(torques), 0.12, atol=1e-6)  # the limit binds at the start
    assert max(r.solve.iterations for s in steps for r in s.robots) >= 1


# ------------------------------------------------ the formation controller's closed loop


def _column(depth: int = 3, **formation) -> Scenario:
    robots = [{"name": "leader", "initial_state": {"speed": 0.6}}]
    followers = []
    for i in range(1, depth + 1):
        robots.append({"name": f"c{i}", "initial_state": {"x": -float(i), "speed": 0.6}})
        ahead = "leader" if i == 1 else f"c{i - 1}"
        followers.append({"name": f"c{i}", "leader": ahead, "distance": 1.0, "angle_deg": 90.0})
    return Scenario.model_validate(
        {"robots": robots, "formation": {"followers": followers, **formation}}
    )


def test_the_paper_is_one_batch_and_the_defaults_go_level_by_level():
    paper, _ = load_scenario(PAPER)
    assert ClosedLoop(paper)._fleet.levels is None
    levels = ClosedLoop(_column(3))._fleet.levels
    assert [level.tolist() for level in levels] == [[0], [1], [2], [3]]


def test_plan_followers_track_the_slots_of_their_leaders_plans():
    loop = ClosedLoop(_column(2, approach=None, slot_heading="leader"))
    for _ in range(5):
        loop.step()
    fleet = loop._fleet
    states = np.array([a.state for a in loop.agents])
    u_prev = np.array([a.controller.u_prev for a in loop.agents])
    plans = np.array([a.controller.plan for a in loop.agents])
    du0 = nominal_increments(plans, fleet.settings.linearise, fleet.settings.shift)
    references = loop._references(states)
    predicted = loop._predicted_positions(states)
    predictions, finite, results, shown = loop._solve_levels(
        states, u_prev, du0, references, predicted
    )
    assert finite.all()
    for follower in (1, 2):
        lead = follower - 1
        planned = predictions[lead].y0 + predictions[lead].Phi @ predictions[lead].increments(
            results[lead]
        )
        expected = formation.plan_references(
            states[lead : lead + 1, :3],
            planned.reshape(1, -1, 3),
            fleet.distances[follower : follower + 1],
            fleet.angles[follower : follower + 1],
            "lateral",
        )[0]
        np.testing.assert_allclose(references[follower], expected, atol=1e-12)
        np.testing.assert_allclose(shown[follower], expected, atol=1e-12)


def test_sqp_iterations_end_at_a_plan_the_qp_no_longer_changes():
    data = _column(1).model_dump()
    data["robots"][1]["initial_state"].update({"y": 0.8, "heading_deg": 20.0})
    data["mpc"].update({"sqp_iterations": 30, "sqp_tolerance": 1e-9})
    loop = ClosedLoop(Scenario.model_validate(data))
    seen = []
    loop.on_qp = lambda name, k, qp, result: seen.append((name, result.x.copy()))
    loop.step()
    assert {name for name, _ in seen} == {"leader", "c1"}
    for _, change in seen:  # the applied QP's own answer: (almost) no change left
        assert np.max(np.abs(change)) <= 1e-6
    one = ClosedLoop(Scenario.model_validate({**data, "mpc": {**data["mpc"], "sqp_iterations": 1}}))
    first = []
    one.on_qp = lambda name, k, qp, result: first.append(np.max(np.abs(result.x)))
    one.step()
    assert max(first) > 1e-3  # a real-time iteration leaves a change a second QP would make


@pytest.mark.parametrize(("solver", "suggested"), [("osqp", "sdn"), ("sdn", "osqp")])
def test_an_abort_never_suggests_the_failing_solver_as_its_fallback(solver, suggested):
    # one iteration: OSQP answers solved_inaccurate, the SDN max_iter, at an early step (the
    # SDN's plain Euler steps: its default method solves each QP of this run in one)
    options = {"max_iter": 1} if solver == "osqp" else {"method": "euler", "max_iter": 1}
    data = {
        "robots": [{"name": "solo", "initial_state": {"speed": 0.5}}],
        "leader_reference": {"type": "line", "speed": 1.0},
        "simulation": {"dt": 0.05, "duration": 1.0},
        "solver": {"name": solver, "options": options},
    }
    loop = ClosedLoop(Scenario.model_validate(data))
    with pytest.raises(SolverFailed) as info:
        list(loop.run())
    message = str(info.value)
    assert f"{solver} did not solve the QP" in message
    assert f"solver.on_failure: hold or {{fallback: {suggested}}}." in message
    assert f"{{fallback: {solver}}}" not in message


def test_an_abort_applies_nothing_of_its_step_and_its_record_says_so():
    """The leader's QP is solved, then a follower's is not (the explicit-Euler network,
    short of its tolerance): the aborted step's record keeps every robot's torques of the
    step before, not the leader's new answer, which was never applied; the leader's solver
    report stays."""
    data = {
        "robots": [
            {"name": "leader", "initial_state": {"speed": 0.85}, "initial_torque": [0.01, 0.02]},
            {"name": "f", "initial_state": {"x": -1.4, "y": 2.61, "heading_deg": 25.0}},
        ],
        "formation": {"followers": [{"name": "f", "leader": "leader", "distance": 2.1,
                                      "angle_deg": 16.7}]},
        "simulation": {"dt": 0.05, "duration": 1.0},
        "solver": {"name": "sdn", "options": {"method": "euler"}},
    }  # fmt: skip
    loop = ClosedLoop(Scenario.model_validate(data))
    applied = [np.array([[0.01, 0.02], [0.0, 0.0]])]  # the torques before step 0
    with pytest.raises(SolverFailed) as info:
        for record in loop.run():
            applied.append(np.array([robot.torque for robot in record.robots]))
    leader, follower = info.value.record.robots
    assert info.value.step == len(applied) - 1 and info.value.robot == "f"
    assert leader.solve.converged and leader.solve.status == "solved"
    np.testing.assert_array_equal(leader.torque, applied[-1][0])
    np.testing.assert_array_equal(follower.torque, applied[-1][1])
    assert follower.solve.policy == "abort"


@pytest.mark.parametrize("where", ["state", "previous_pose", "u_prev", "plan"])
def test_a_state_or_plan_set_between_steps_is_the_one_the_next_step_reads(where):
    # the step stacks the agents' states, previous poses, last torques and plans from the
    # rows it handed out; one replaced between steps must be read, as a loop that stacks
    # anew reads it (a previous pose: the leader's, which its followers' references read)
    scenario, _ = load_scenario(PAPER)  # one batch: the fleet's step concludes at once
    loops = [ClosedLoop(scenario), ClosedLoop(scenario)]
    for loop in loops:
        for _ in range(3):
            loop.step()
        agent = loop.agents[0 if where == "previous_pose" else 2]
        holder = agent if where in ("state", "previous_pose") else agent.controller
        value = getattr(holder, where)
        setattr(holder, where, value + np.linspace(0.01, 0.02, value.size).reshape(value.shape))
    for agent in loops[1].agents:  # every value the agents' own: stacked one by one
        agent.state, agent.previous_pose = agent.state.copy(), agent.previous_pose.copy()
        agent.controller.u_prev = agent.controller.u_prev.copy()
        agent.controller.plan = agent.controller.plan.copy()
    assert not any(rows.whole for name, rows in loops[1]._held.items() if name != "last_result")
    assert sum(not rows.whole for rows in loops[0]._held.values()) == 1, "one value replaced"
    for _ in range(3):
        records = [loop.step() for loop in loops]
        for a, b in zip(records[0].robots, records[1].robots, strict=True):
            np.testing.assert_array_equal(a.state, b.state)
            np.testing.assert_array_equal(a.torque, b.torque)
    untouched = ClosedLoop(scenario)
    for _ in range(6):
        last = untouched.step()
    assert not np.array_equal(last.robots[2].torque, records[0].robots[2].torque)  # it was read


def test_a_records_arrays_changed_by_their_reader_leave_the_results_alone():
    scenario, _ = load_scenario(PAPER)  # one batch: the records are the batch's arrays
    loop = ClosedLoop(scenario)
    record = loop.step()
    assert record.fleet is not None
    residual = loop.agents[1].controller.last_result.residual
    iterations = loop.agents[1].controller.last_result.iterations
    for name in ("residual", "solve_time", "iterations"):
        getattr(record.fleet, name)[:] = 99
    record.fleet.converged[:] = False
    result = loop.agents[2].controller.last_result  # made after the change
    assert result.converged and result.residual != 99 and result.iterations != 99
    assert loop.agents[1].controller.last_result.residual == residual
    assert loop.agents[1].controller.last_result.iterations == iterations
