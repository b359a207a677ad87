"""The solver failure policies, soft output limits and numerical guards of the closed loop.

A QP made infeasible on purpose: one robot on the line y = 0 with the output limit
1 <= y <= 2 over the whole horizon, which no torque can meet at once.
"""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
import yaml
from log_records import decode_all
from pydantic import ValidationError
from typer.testing import CliRunner

from formcli.cli.main import app
from formcli.errors import NonFiniteValue, SolverFailed
from formcli.log.reader import read_log, summarize
from formcli.log.writer import EVENTS_TOPIC
from formcli.loop.closed_loop import ClosedLoop
from formcli.model.mpc import predict
from formcli.model.robot import RobotParams
from formcli.scenario import Scenario, problem_size

runner = CliRunner()

INFEASIBLE = {
    "name": "infeasible",
    "robots": [{"name": "solo", "initial_state": {"speed": 0.5}}],
    "leader_reference": {"type": "line", "speed": 0.5},
    "mpc": {
        "horizon": 8,
        "control_horizon": 2,
        "output_limits": {"min": [None, 1.0, None], "max": [None, 2.0, None]},
    },
    "simulation": {"dt": 0.05, "duration": 0.5},
}


def scenario(on_failure=None, soft=None, base=INFEASIBLE, **solver) -> Scenario:
    data = copy.deepcopy(base)
    data.setdefault("solver", {}).update(solver)
    if on_failure is not None:
        data["solver"]["on_failure"] = on_failure
    if soft is not None:
        data["mpc"]["soft_output_limits"] = soft
    return Scenario.model_validate(data)


def two_robots(**changes) -> dict:
    data = copy.deepcopy(INFEASIBLE)
    data["robots"].append({"name": "mate", "initial_state": {"x": -0.6, "y": 2.0, "speed": 0.5}})
    data["formation"] = {
        "followers": [{"name": "mate", "leader": "solo", "distance": 2.1, "angle_deg": 16.7}]
    }
    data.update(changes)
    return data


# ---------------------------------------------------------------------------- policies


def test_default_policy_is_abort_and_the_sdn_never_says_solved():
    loop = ClosedLoop(scenario())
    assert loop.policy_name == "abort"
    with pytest.raises(SolverFailed) as info:
        loop.step()
    error = info.value
    assert (error.robot, error.step, error.exit_code) == ("solo", 0, 3)
    (robot,) = error.record.robots
    assert robot.solve.policy == "abort"
    assert not robot.solve.converged and robot.solve.status != "solved"
    assert robot.solve.status in ("primal_infeasible", "max_iter")
    np.testing.assert_array_equal(robot.torque, [0.0, 0.0])  # nothing applied
    message = str(error)
    assert "step 0" in message and "robot 'solo'" in message and "on_failure is abort" in message
    assert "soft_output_limits" in message
    assert loop.policy_uses == {"abort": 1}


def test_abort_records_later_robots_as_skipped():
    loop = ClosedLoop(Scenario.model_validate(two_robots()))
    with pytest.raises(SolverFailed) as info:
        loop.step()
    solo, mate = info.value.record.robots
    assert (solo.name, mate.name) == ("solo", "mate")
    assert solo.solve.policy == "abort"
    assert mate.solve.policy == ""  # the policy was used once, by solo
    assert mate.solve.status == "skipped" and mate.solve.iterations == 0
    assert np.isfinite(mate.distance)  # its measured state is real


def test_hold_applies_the_previous_torques_and_counts_every_use():
    loop = ClosedLoop(scenario("hold"))
    records = list(loop.run())
    assert len(records) == 10
    for record in records:
        (robot,) = record.robots
        assert robot.solve.policy == "hold" and not robot.solve.converged
        np.testing.assert_array_equal(robot.torque, [0.0, 0.0])
    assert loop.policy_uses == {"hold": 10}
    assert sum(loop.failures.values()) == 10
    assert loop.summary()["policy_uses"] == {"hold": 10}


# The explicit-Euler network stops after 3 steps: short of its tolerance whenever a torque
# limit binds, QPs that OSQP solves.
FALLS_SHORT = {
    "name": "falls-short",
    "robots": [{"name": "solo", "initial_state": {"speed": 0.3}}],
    "leader_reference": {"type": "line", "speed": 1.0},
    "mpc": {
        "horizon": 10,
        "control_horizon": 2,
        "torque_limits": {"min": [-0.05, -0.05], "max": [0.05, 0.05]},
    },
    "simulation": {"dt": 0.05, "duration": 1.0},
    "solver": {"name": "sdn", "options": {"method": "euler", "max_iter": 3}},
}


def test_fallback_solves_what_the_primary_cannot():
    s = scenario({"fallback": "osqp"}, base=FALLS_SHORT)
    loop = ClosedLoop(s)
    records = list(loop.run())
    policies = [r.robots[0].solve.policy for r in records]
    assert "fallback:osqp" in policies and set(policies) <= {"", "fallback:osqp"}
    assert all(r.robots[0].solve.converged for r in records)  # the applied answers
    torques = np.array([r.robots[0].torque for r in records])
    assert np.max(np.abs(torques)) <= 0.05 + 1e-6
    assert loop.policy_uses["fallback:osqp"] == policies.count("fallback:osqp")
    assert sum(loop.failures.values()) == policies.count("fallback:osqp")
    # one fallback instance per robot, separate from the primary
    assert loop.agents[0].fallback is not None and loop.agents[0].fallback.name == "osqp"


def test_fallback_that_fails_too_then_holds_or_aborts():
    loop = ClosedLoop(scenario({"fallback": "osqp", "then": "hold"}))
    records = list(loop.run(3))
    assert [r.robots[0].solve.policy for r in records] == ["hold"] * 3
    assert loop.policy_uses == {"hold": 3, "fallback:osqp failed": 3}
    with pytest.raises(SolverFailed) as info:
        ClosedLoop(scenario({"fallback": "osqp"})).step()
    assert "nor did the fallback osqp" in str(info.value)


def test_a_backend_that_raises_is_a_failure_not_a_crash(monkeypatch):
    loop = ClosedLoop(scenario("hold", base={**INFEASIBLE, "mpc": {"horizon": 5}}))

    def broken(qp, warm_start=None):
        raise RuntimeError("plugin bug")

    monkeypatch.setattr(loop.agents[0].solver, "solve", broken)
    (robot,) = loop.step().robots
    assert robot.solve.policy == "hold" and robot.solve.status.startswith("error (RuntimeError")


def test_apply_policy_for_comparisons():
    loop = ClosedLoop(scenario(), on_failure="apply")
    (robot,) = loop.step().robots
    assert robot.solve.policy == "apply" and not robot.solve.converged


def test_solver_setup_errors_name_the_field():
    from formcli.errors import SolverSetupError

    with pytest.raises(SolverSetupError) as info:
        ClosedLoop(scenario({"fallback": "osqp", "options": {"no_such_option": 1}}))
    assert info.value.loc == ("solver", "on_failure", "options")
    with pytest.raises(SolverSetupError) as info:
        ClosedLoop(scenario(options={"method": "magic"}))
    assert info.value.loc == ("solver", "options")
    with pytest.raises(SolverSetupError) as info:
        ClosedLoop(scenario(), solver="nosuch")
    assert info.value.loc is None


# ------------------------------------------------------------------------- soft limits


def test_soft_output_limits_keep_the_qp_feasible():
    loop = ClosedLoop(scenario(soft={"penalty": 1000.0}))
    records = list(loop.run())
    assert all(r.robots[0].solve.converged and r.robots[0].solve.policy == "" for r in records)
    assert loop.slack_exceeded == len(records)
    assert 0.5 < loop.max_slack <= 1.0 + 1e-9  # y starts at 0, the limit is y >= 1


def test_soft_limits_that_can_be_met_change_nothing(paper_data):
    paper_data["mpc"]["output_limits"] = {"min": [None, -10.0, None], "max": [None, 10.0, None]}
    hard = list(ClosedLoop(Scenario.model_validate(paper_data)).run(20))
    paper_data["mpc"]["soft_output_limits"] = {"penalty": 100.0, "linear_penalty": 1.0}
    loop = ClosedLoop(Scenario.model_validate(paper_data))
    soft = list(loop.run(20))
    assert loop.slack_exceeded == 0
    for a, b in zip(hard[-1].robots, soft[-1].robots, strict=True):
        np.testing.assert_allclose(a.state, b.state, atol=1e-8)


def test_soft_qp_structure():
    s = scenario(soft={"penalty": 50.0, "linear_penalty": 2.0}).mpc.settings()
    N, Nu = s.horizon, s.control_horizon
    reference = np.column_stack([np.arange(1, N + 1) * 0.05, np.zeros(N), np.zeros(N)])
    prediction = predict(
        RobotParams(), s, 0.05, np.array([0, 0, 0, 0.5, 0]), np.zeros(2), np.zeros(4), reference
    )
    qp = prediction.qp
    assert qp.n == Nu * 2 + 1  # one slack: only y has limits
    np.testing.assert_allclose(qp.W[-1, -1], 2 * 50.0)
    np.testing.assert_allclose(qp.c[-1], 2.0)
    assert np.all(np.linalg.eigvalsh(qp.W) > 0)
    # torque rows (Nu*2), one lower and one upper row per horizon step, then s >= 0
    assert qp.p == Nu * 2 + 2 * N + 1
    np.testing.assert_array_equal(qp.E[-1], [0.0] * (Nu * 2) + [1.0])
    assert qp.l[-1] == 0.0 and qp.h[-1] == np.inf
    assert np.all(np.isinf(qp.h[Nu * 2 : Nu * 2 + N]))  # lower rows are one-sided
    assert np.all(np.isinf(qp.l[Nu * 2 + N : Nu * 2 + 2 * N]))


# ---------------------------------------------------------------------- numerical guards


def _past_validation(monkeypatch) -> None:
    """Let a file whose first QP is not finite through validation, which refuses it (exit 2,
    formcli.scenario.problem_size): the run-time guard below must still stop a run whose QP turns
    non-finite, and these tests reach it the short way."""
    monkeypatch.setattr(problem_size, "conditioning_issues", lambda *args: [])


def test_non_finite_qp_stops_the_run(monkeypatch):
    data = copy.deepcopy(INFEASIBLE)
    data["mpc"] = {"horizon": 5, "control_horizon": 2}
    data["robots"][0]["initial_state"]["speed"] = 1e200
    with pytest.raises(ValidationError, match="numerically singular"):
        scenario("hold", base=data)  # refused before it runs...
    _past_validation(monkeypatch)  # ...and stopped if it runs
    loop = ClosedLoop(scenario("hold", base=data))
    with pytest.raises(NonFiniteValue) as info:
        loop.step()
    assert (info.value.robot, info.value.step) == ("solo", 0)
    assert "its QP has entries that are not finite" in str(info.value)


def test_a_non_finite_safety_row_stops_the_run(monkeypatch):
    """The safety rows' kernel checks its rows itself (``predict_many`` then skips the QP's
    pass over them): a robot whose neighbour's predicted path is not finite gets a separation
    row that is not, and the run stops at that robot, not at the one whose plan it is."""
    loop = ClosedLoop(Scenario.model_validate(two_robots(mpc={"horizon": 5})))
    assert loop._safety is not None  # (robots keep apart by default)
    loop.step()
    predicted = loop._predicted_positions

    def spoilt(states):
        out = predicted(states).copy()
        out[1] = np.inf  # "mate"'s path, as "solo" sees it (its follower: solved after it)
        return out

    monkeypatch.setattr(loop, "_predicted_positions", spoilt)
    with pytest.raises(NonFiniteValue) as info:
        loop.step()
    assert (info.value.robot, info.value.step) == ("solo", 1)
    assert "its QP has entries that are not finite" in str(info.value)


def test_non_finite_state_stops_the_run():
    loop = ClosedLoop(Scenario.model_validate(two_robots(mpc={"horizon": 5})))
    loop.step()
    loop.agents[1].state[3] = np.nan
    with pytest.raises(NonFiniteValue) as info:
        loop.step()
    assert (info.value.robot, info.value.step) == ("mate", 1)
    assert "state is not finite" in str(info.value) and "u = nan" in str(info.value)


# ------------------------------------------------------------------------------ the CLI


def _run(tmp_path, data, *args):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "run.mcap"
    result = runner.invoke(app, ["run", str(path), "--out", str(out), *args])
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    return result, out


def test_cli_abort_exits_3_with_the_log_finalised(tmp_path):
    result, out = _run(tmp_path, INFEASIBLE)
    assert result.exit_code == 3, result.output
    assert "run aborted: step 0" in result.output and "robot 'solo'" in result.output
    log = read_log(out)
    assert log.finished and log.result.status == "aborted"
    assert log.steps == 1  # the failed step, as it failed
    assert log.robots["solo"].policy == ["abort"]
    assert log.result.extra["policy_uses"] == {"abort": 1}
    assert not list(tmp_path.glob(".*.partial"))


def test_cli_abort_counts_only_the_failed_qp_not_the_skipped_robots(tmp_path):
    # the leader cannot meet 1 <= y <= 2 at once: its QP fails, the two followers are skipped
    data = two_robots()
    data["robots"].append({"name": "third", "initial_state": {"x": -0.6, "y": -2.0}})
    data["formation"]["followers"].append(
        {"name": "third", "leader": "solo", "distance": 2.1, "angle_deg": -16.7}
    )
    result, out = _run(tmp_path, data)
    assert result.exit_code == 3, result.output
    log = read_log(out)
    assert [log.robots[n].status[0] for n in ("mate", "third")] == ["skipped", "skipped"]
    stats = summarize(log)["solver_stats"]
    assert stats["not_converged"] == 1
    assert stats["policy_uses"] == {"abort": 1}
    assert stats["iterations"]["max"] == log.robots["solo"].iterations[0] > 0
    assert stats["solve_time_ms"]["median"] == log.robots["solo"].solve_time_ms[0] > 0
    assert "not converged: 1" in result.output and "failure policy used: abort x1" in result.output
    events = [d.message.message for d in decode_all(out) if d.topic == EVENTS_TOPIC]
    assert len(events) == 2 and all(e.startswith("solo: ") for e in events)
    assert "QP not converged" in events[0] and "failure policy 'abort'" in events[1]


def test_cli_hold_counts_the_policy_in_the_summary(tmp_path):
    data = copy.deepcopy(INFEASIBLE)
    data["solver"] = {"on_failure": "hold"}
    result, out = _run(tmp_path, data)
    assert result.exit_code == 0, result.output
    assert "failure policy hold: 10 QPs not solved by sdn" in result.output
    assert "policy used: hold 10" in result.output
    log = read_log(out)
    assert log.result.status == "completed" and log.robots["solo"].policy == ["hold"] * 10
    assert log.result.extra["on_failure"] == "hold"


def test_cli_soft_limits_report_their_use(tmp_path):
    data = copy.deepcopy(INFEASIBLE)
    data["mpc"]["soft_output_limits"] = {"penalty": 1000.0}
    result, _ = _run(tmp_path, data)
    assert result.exit_code == 0, result.output
    assert "not needed (every QP solved)" in result.output
    assert "soft output limits exceeded at 10 robot-steps" in result.output


def test_cli_non_finite_exits_3(tmp_path, monkeypatch):
    data = copy.deepcopy(INFEASIBLE)
    data["mpc"] = {"horizon": 5, "control_horizon": 2}
    data["robots"][0]["initial_state"]["speed"] = 1e200
    result, out = _run(tmp_path, data)
    assert result.exit_code == 2 and "numerically singular" in result.output, result.output
    assert not out.exists()
    _past_validation(monkeypatch)
    result, out = _run(tmp_path, data)
    assert result.exit_code == 3, result.output
    assert "step 0" in result.output and "not finite" in result.output
    log = read_log(out)
    assert log.result.status == "aborted" and log.steps == 0


@pytest.mark.parametrize(
    "on_failure, policy",
    [("hold", "hold"), ({"fallback": "osqp"}, "fallback:osqp")],
)
def test_cli_not_converged_counts_the_solvers_failures_under_every_policy(
    tmp_path, on_failure, policy
):
    # With a fallback, the logged record is the fallback's converged answer; the summary's
    # `not converged` once said 0 there while `hold` counted the same failures.
    data = copy.deepcopy(FALLS_SHORT)
    data["solver"]["on_failure"] = on_failure
    result, out = _run(tmp_path, data)
    assert result.exit_code == 0, result.output
    log = read_log(out)
    failed = log.robots["solo"].policy.count(policy)
    assert failed > 0 and set(log.robots["solo"].policy) <= {"", policy}
    assert f"{failed} QPs not solved by sdn" in result.output
    stats = summarize(log)["solver_stats"]
    assert stats["not_converged"] == failed
    assert stats["policy_uses"] == {policy: failed}
    assert re.search(rf"not converged: {failed}\b", result.output), result.output
