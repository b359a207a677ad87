"""formcli.scenario.problem_size: QPs that cannot run are refused before the first step, with what
they would need (issue 11, row 7)."""

from __future__ import annotations

import numpy as np
import pytest
from paths import PAPER

from formcli.model.mpc import predict
from formcli.scenario import load_scenario
from formcli.scenario.limits import MAX_CONDITION, MAX_QP_BYTES, MAX_STEP_FLOP
from formcli.scenario.models import MPC, Robot
from formcli.scenario.problem_size import conditioning_issues, qp_size, size_issues


def _mpc(**fields) -> MPC:
    return MPC.model_validate(fields)


@pytest.mark.parametrize(
    "fields",
    [
        {"horizon": 20, "control_horizon": 3},
        {
            "horizon": 30,
            "control_horizon": 5,
            "output_limits": {"min": [None, -1, None], "max": [None, 1, None]},
        },
        {
            "horizon": 12,
            "control_horizon": 4,
            "torque_increment_limits": {"min": [-0.1, -0.1], "max": [0.1, 0.1]},
            "output_limits": {"min": [None, -1, None], "max": [None, 1, 0.5]},
            "soft_output_limits": {"penalty": 10.0},
        },
    ],
)
def test_the_dimensions_are_those_of_the_qp_the_mpc_builds(fields):
    scenario, _ = load_scenario(PAPER)
    mpc = _mpc(**fields)
    robot = scenario.robots[0]
    settings = mpc.settings()
    Nu, N = mpc.control_horizon, mpc.horizon
    qp = predict(
        robot.params(),
        settings,
        0.05,
        robot.initial_state.vector(),
        np.zeros(2),
        np.zeros(2 * Nu),
        np.zeros((N, 3)),
    ).qp
    size = qp_size(mpc)
    assert (size.variables, size.rows) == (qp.n, qp.p)


def test_the_paper_problem_is_small():
    scenario, _ = load_scenario(PAPER)
    size = qp_size(scenario.mpc)
    assert size.bytes < 1e5 and size.flop < 1e6
    assert size_issues(scenario.mpc, 3) == []
    assert conditioning_issues(list(scenario.robots), scenario.mpc, 0.05) == []


@pytest.mark.parametrize(
    "horizon, control_horizon, words",
    [
        (10**9, 3, "134 GiB of memory per QP"),  # MemoryError at 22 GiB before
        (10_000, 10_000, "19.4 GiB of memory per QP"),
        (2_000, 2_000, "about 17 min at 2 GFLOP/s"),
    ],
)
def test_too_large_problems_say_what_they_would_need(horizon, control_horizon, words):
    mpc = MPC.model_construct(
        **{**MPC().__dict__, "horizon": horizon, "control_horizon": control_horizon}
    )
    issues = size_issues(mpc, 3)
    assert len(issues) == 1
    loc, message = issues[0]
    assert loc == ("mpc",) and words in message
    assert f"N = {horizon:,} and Nu = {control_horizon:,}" in message
    assert "Reduce mpc.horizon or mpc.control_horizon" in message


def test_the_work_of_every_robot_counts():
    mpc = _mpc(horizon=300, control_horizon=100)
    size = qp_size(mpc)
    assert size.bytes < MAX_QP_BYTES
    robots = int(MAX_STEP_FLOP / size.flop)  # just within the limit
    assert size_issues(mpc, robots) == []
    ((loc, message),) = size_issues(mpc, robots + 1)
    assert "operations per step" in message and f"the {robots + 1} robots" in message


# the paper's MPC (scenarios/paper.yaml): moves at steps 0..Nu-1, world-frame pose errors only
PAPER_MPC = {
    "move_blocking": "none",
    "error_frame": "world",
    "Q": [100.0, 500.0, 0.1],
    "speed_weights": [0.0, 0.0],
}


def test_a_numerically_singular_first_qp_is_refused():
    robot = Robot(name="r", initial_state={"speed": 0.85})
    short = _mpc(horizon=20, control_horizon=3, **PAPER_MPC)
    assert conditioning_issues([robot], short, 0.05) == []
    ((loc, message),) = conditioning_issues(
        [robot, robot.model_copy(update={"name": "s"})],
        _mpc(horizon=10_000, control_horizon=3, **PAPER_MPC),
        0.05,
    )
    assert loc == ("mpc", "horizon")
    assert "robot 'r' (and 1 more robot) is numerically singular" in message
    assert f"above {MAX_CONDITION:.0e}" in message and "N dt = 500 s" in message
    # the same horizon in time, with a longer step: as singular
    ((_, message),) = conditioning_issues(
        [robot], _mpc(horizon=1000, control_horizon=3, **PAPER_MPC), 0.5
    )
    assert "N dt = 500 s" in message


def test_a_singular_qp_caused_by_a_robot_constant_is_located_at_it():
    mpc = _mpc(horizon=20, control_horizon=3, **PAPER_MPC)
    fine = Robot(name="a", initial_state={"speed": 0.85})
    # (inside the constants' physical range, docs/SCENARIOS.md)
    tiny = Robot(name="b", inertia=1e-9, initial_state={"speed": 0.85})
    ((loc, message),) = conditioning_issues([fine, tiny], mpc, 0.05)
    assert loc == ("robots", 1, "inertia")  # not mpc.horizon, which the file may not have
    assert "robot 'b' is numerically singular" in message
    assert "its inertia 1e-09 kg·m² is too extreme" in message
    assert "default inertia 1 kg·m²" in message
    assert "check the robot's inertia" in message and "horizon" not in message
    # constants at their defaults: the horizon is the cause, as before
    ((loc, _),) = conditioning_issues(
        [fine], _mpc(horizon=10_000, control_horizon=3, **PAPER_MPC), 0.05
    )
    assert loc == ("mpc", "horizon")


def test_validate_locates_a_singular_qp_at_the_robots_constant(tmp_path):
    from cli_helpers import invoke

    path = tmp_path / "d5.yaml"
    path.write_text(
        "name: d5\nrobots:\n  - name: leader\n    inertia: 1e-9\n"
        "simulation: {dt: 0.05, duration: 1.0}\n"
    )
    result = invoke("validate", path)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "d5.yaml:4:5: robots.0.inertia: the first QP of robot 'leader'" in result.output


def test_the_check_is_of_the_qp_actually_built():
    # spread moves and speed weights (the default controller) keep the same horizon usable
    robot = Robot(name="r", initial_state={"speed": 0.85})
    assert conditioning_issues([robot], _mpc(horizon=10_000, control_horizon=3), 0.05) == []


@pytest.mark.parametrize("name", ["paper", "column-obstacles", "crossing-wedges"])
def test_the_safety_rows_are_counted_as_the_loop_builds_them(name):
    """Each robot's QP of the loop has the sized rows; its slack columns (one per safety
    group, each with its ``s >= 0`` row) are counted at their most: a QP whose plan needs no
    slack leaves them out (``model.mpc.predict_many``)."""
    from paths import SCENARIOS

    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario.problem_size import SafetyRows

    scenario, _ = load_scenario(SCENARIOS / f"{name}.yaml")
    shapes = set()
    loop = ClosedLoop(scenario, solver="sdn", on_qp=lambda r, k, qp, res: shapes.add((qp.n, qp.p)))
    for _ in loop.run(2):
        pass
    dt = scenario.simulation.dt
    rows = SafetyRows.of(
        scenario.safety, len(scenario.robots), len(scenario.obstacles), scenario.mpc, dt
    )
    assert rows.rows > 0 and rows.slacks >= 2
    size = qp_size(scenario.mpc, rows)
    bare = qp_size(scenario.mpc)
    assert (size.variables, size.rows) == (
        bare.variables + rows.slacks,
        bare.rows + rows.rows + rows.slacks,
    )
    # (no slack in use in the first steps: every slack column left out)
    assert shapes == {(size.variables - rows.slacks, size.rows - rows.slacks)}
    assert size.bytes > bare.bytes and size.flop > bare.flop


def test_the_condition_counts_the_safety_slacks():
    """The slacks' diagonal ``2 SLACK_QUADRATIC`` is an eigenvalue of the QP's ``W``: a
    Hessian whose eigenvalues all lie above it is worse conditioned with the slacks."""
    from formcli.model.avoidance import SLACK_QUADRATIC
    from formcli.scenario.problem_size import _condition

    W = np.diag([1e3, 1e4])
    assert _condition(W) == pytest.approx(10.0)
    assert _condition(W, 2.0 * SLACK_QUADRATIC) == pytest.approx(1e4 / (2.0 * SLACK_QUADRATIC))
    assert _condition(np.diag([1.0, 3.0]), 2.0) == pytest.approx(3.0)  # inside: unchanged
