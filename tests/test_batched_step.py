"""The closed loop's batched step: every robot's QP built (and, for the SDN, solved) in one
compiled call must give exactly the numbers of the per-robot path, and its kernels exactly
the numbers of the Python functions they stand for."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from formcli.solvers import QP, get_solver
from paths import PAPER, SCENARIOS

from formcli import formation
from formcli.closed_loop import ClosedLoop, _pose_before
from formcli.errors import NonFiniteValue
from formcli.robot import RobotParams, step
from formcli.rollout import plant_steps
from formcli.scenario import Scenario
from formcli.trajectory import Circle, StraightLine, StraightQuadratic, Waypoints

PAPER_DATA = yaml.safe_load(PAPER.read_text(encoding="utf-8"))


def _fields(record) -> list:
    """Every field of a step record but the (wall-clock) solve times."""
    out = [record.index, record.time]
    for r in record.robots:
        s = r.solve
        out += [r.name, r.state, r.torque, r.reference, r.distance, r.angle]
        out += [s.status, s.converged, s.iterations, s.residual, s.policy]
    return out


def _assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        for fa, fb in zip(_fields(ra), _fields(rb), strict=True):
            if isinstance(fa, np.ndarray):
                np.testing.assert_array_equal(fa, fb)
            else:
                assert fa == fb or (fa != fa and fb != fb), (fa, fb)


def _run(scenario: Scenario, steps: int, batched: bool, **options) -> list:
    loop = ClosedLoop(scenario, **options)
    if not batched:
        loop._batch = None  # the per-robot path
    return list(loop.run(steps))


def _paper(**mpc) -> Scenario:
    data = copy.deepcopy(PAPER_DATA)
    data["mpc"].update(mpc)
    return Scenario.model_validate(data)


@pytest.mark.parametrize(
    "mpc",
    [
        {},
        {"linearise": "hold"},
        {"torque_increment_limits": {"min": [-0.01, -0.01], "max": [0.01, 0.01]}},
        {"torque_limits": {"min": [None, None], "max": [None, None]}},
    ],
    ids=["paper", "hold", "increment-limits", "no-rows"],
)
def test_batched_sdn_step_is_the_per_robot_step_bit_for_bit(mpc):
    scenario = _paper(**mpc)
    loop = ClosedLoop(scenario)
    assert loop._batch is not None and loop._batch.sdn
    _assert_same(_run(scenario, 120, True), _run(scenario, 120, False))


def test_batched_build_with_another_solver_is_the_per_robot_step():
    scenario = _paper()
    _assert_same(_run(scenario, 40, True, solver="osqp"), _run(scenario, 40, False, solver="osqp"))


def test_batched_step_with_chained_followers():
    scenario = Scenario.model_validate(yaml.safe_load((SCENARIOS / "grid100.yaml").read_text()))
    _assert_same(_run(scenario, 3, True), _run(scenario, 3, False))


def test_output_limits_take_the_per_robot_path():
    scenario = _paper(output_limits={"min": [None, -10.0, None], "max": [None, 10.0, None]})
    assert ClosedLoop(scenario)._batch is None


def test_on_qp_sees_every_robot_in_order_with_the_qp_of_the_per_robot_path():
    seen: dict[bool, list] = {True: [], False: []}
    for batched in (True, False):
        loop = ClosedLoop(_paper(), on_qp=lambda *args, b=batched: seen[b].append(args))
        if not batched:
            loop._batch = None
        list(loop.run(3))
    assert [(name, k) for name, k, _, _ in seen[True]] == [
        (name, k) for k in range(3) for name in ("leader", "follower1", "follower2")
    ]
    for (_, _, qp, result), (_, _, expected, solved) in zip(seen[True], seen[False], strict=True):
        for field in ("W", "c", "E", "l", "h"):
            np.testing.assert_array_equal(getattr(qp, field), getattr(expected, field))
        np.testing.assert_array_equal(result.x, solved.x)


def test_a_non_finite_state_stops_the_batched_run_after_the_robots_before_it():
    seen = []
    loop = ClosedLoop(_paper(), on_qp=lambda name, k, qp, result: seen.append((name, k)))
    loop.step()
    loop.agents[2].state[3] = np.nan
    with pytest.raises(NonFiniteValue) as info:
        loop.step()
    assert (info.value.robot, info.value.step) == ("follower2", 1)
    assert "state is not finite" in str(info.value)
    assert seen[3:] == [("leader", 1), ("follower1", 1)]  # concluded as the per-robot path


# ------------------------------------------------------------------------------ kernels


def test_step_references_are_follower_references():
    rng = np.random.default_rng(3)
    count, horizon, dt = 6, 20, 0.05
    leaders = np.array([-1, 0, 0, 1, 2, 1])
    for first in (True, False):
        for _ in range(50):
            states = rng.normal(size=(count, 5)) * [5, 5, 4, 1, 0.5]
            previous = states[:, :3] + rng.normal(size=(count, 3)) * 0.05
            distances = rng.uniform(0.5, 3, count)
            angles = rng.uniform(-np.pi, np.pi, count)
            for convention in ("lateral", "heading"):
                out = np.zeros((count, horizon + 1, 3))
                formation.step_references(
                    states,
                    previous,
                    leaders,
                    distances,
                    angles,
                    formation.offset_angle(convention),
                    first,
                    dt,
                    out,
                )
                for b in range(1, count):
                    lead = leaders[b]
                    before = (
                        _pose_before(states[lead, :3], states[b, 3], states[b, 4], dt)
                        if first
                        else previous[lead]
                    )
                    now, ahead = formation.follower_references(
                        states[lead, :3], before, dt, horizon, distances[b], angles[b], convention
                    )
                    np.testing.assert_array_equal(out[b, 0], now)
                    np.testing.assert_array_equal(out[b, 1:], ahead)
                np.testing.assert_array_equal(out[0], 0.0)  # a root's rows are left alone


def test_step_measures_are_measure():
    rng = np.random.default_rng(4)
    leaders = np.array([-1, 0, 1, 0])
    for _ in range(200):
        states = rng.normal(size=(4, 5)) * [5, 5, 10, 1, 1]
        for convention in ("lateral", "heading"):
            out = formation.step_measures(states, leaders, formation.offset_angle(convention))
            assert np.all(np.isnan(out[0]))
            for b in (1, 2, 3):
                expected = formation.measure(states[leaders[b], :3], states[b, :3], convention)
                assert tuple(out[b]) == expected


def test_plant_steps_are_robot_step():
    rng = np.random.default_rng(5)
    params = [RobotParams(), RobotParams(mass=3.0, wheel_radius=0.07, inertia=0.5)]
    consts = np.array([[p.mass, p.wheel_radius, p.half_axle, p.inertia] for p in params])
    for _ in range(100):
        states = rng.normal(size=(2, 5)) * [5, 5, 4, 1, 1]
        torques = rng.normal(size=(2, 2))
        out = plant_steps(consts, states, torques, 0.05)
        for b, p in enumerate(params):
            np.testing.assert_array_equal(out[b], step(p, states[b], torques[b], 0.05))


@pytest.mark.parametrize(
    "reference",
    [
        StraightQuadratic(),
        StraightLine(heading_deg=170.0),
        Circle(radius=2.0, clockwise=True),
        Waypoints(points=[(0, 0), (3, 0), (3, -3), (-1, -1)]),
    ],
    ids=lambda r: r.type,
)
def test_pose_table_windows_are_poses(reference):
    dt, horizon = 0.05, 20
    table = reference.pose_table(np.arange(500) * dt)
    assert table is not None
    for k in range(0, 500 - horizon, 7):
        window = reference.poses((k + np.arange(horizon + 1)) * dt)
        np.testing.assert_array_equal(table[k : k + horizon + 1], window)


def test_loop_runs_past_its_table():
    scenario = _paper()
    loop = ClosedLoop(scenario)
    length = len(loop._table)
    records = list(loop.run(length + 5))
    assert len(loop._table) > length + 5
    expected = scenario.leader_reference.poses(np.array([(length + 4) * scenario.simulation.dt]))
    np.testing.assert_array_equal(records[-1].robots[0].reference, expected[0])


# ------------------------------------------------------------------------------ solvers


def test_solve_stacked_is_solve_one_by_one():
    scenario = _paper()
    kept = []
    list(ClosedLoop(scenario, on_qp=lambda *args: kept.append(args[2])).run(5))
    qps = [QP(W=q.W, c=q.c, E=q.E, l=q.l, h=q.h) for q in kept[-3:]]
    sdn = get_solver("sdn")
    one = [sdn.solve(qp) for qp in qps]
    stacked = sdn.solve_stacked(
        np.stack([q.W for q in qps]),
        np.stack([q.c for q in qps]),
        np.stack([q.E for q in qps]),
        np.stack([q.l for q in qps]),
        np.stack([q.h for q in qps]),
        np.zeros((3, qps[0].p)),
    )
    for a, b in zip(one, stacked, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.z, b.z)
        assert (a.status, a.iterations, a.residual) == (b.status, b.iterations, b.residual)
        assert a.info == b.info


def test_trusted_qp_keeps_its_arrays():
    W, c, E = np.eye(2), np.ones(2), np.ones((1, 2))
    l, h = np.zeros(1), np.ones(1)
    qp = QP.trusted(W, c, E, l, h)
    assert qp.W is W and qp.c is c and qp.E is E and qp.l is l and qp.h is h
    assert (qp.n, qp.p) == (2, 1)
    with pytest.raises(AttributeError):
        qp.W = W  # frozen like any QP
