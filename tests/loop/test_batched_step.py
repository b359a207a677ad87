"""The closed loop's one step path: every robot's QP built (and, for the SDN, solved) in one
compiled call.

Two kinds of check, chosen per pair of computations:

- *The same compiled code* (a robot's QP built alone or with the formation, both by
  ``rollout.step_qps``; its plan's poses ``y0 + Phi v``, both by ``rollout.plan_poses``;
  ``robot.step`` and ``rollout.plant_steps``, both ``euler_step``; the
  stacked SDN and the one-by-one SDN, both ``sdn._implicit``): equal to the last bit on every
  CPU, asserted bit for bit.
- *Different code* (the loop against a robot-by-robot loop written here from the numpy
  formulas of ``formation`` and ``trajectory``; the compiled kernels against those formulas):
  numpy's transcendental functions (AVX-512 ``arctan2``, ``cos``, ``sin``) and numba's may
  differ in the last place, so these compare with a stated tolerance.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest
import yaml
from formcli.solvers import QP, get_solver
from paths import PAPER, SCENARIOS

from formcli.errors import NonFiniteValue
from formcli.loop.closed_loop import ClosedLoop
from formcli.model import formation
from formcli.model.robot import RobotParams, step
from formcli.model.rollout import plan_poses, plant_steps
from formcli.scenario import Scenario
from formcli.scenario.trajectory import Circle, StraightLine, StraightQuadratic, Waypoints

PAPER_DATA = yaml.safe_load(PAPER.read_text(encoding="utf-8"))

#: The loop and the robot-by-robot loop below differ only in the last bits of the references
#: (numpy against numba transcendental functions); the MPC loop is contracting, so states and
#: torques stay within this of each other (they differ by about 1e-15; the golden logs are
#: compared at 1e-7 relative).
LOOP_RTOL, LOOP_ATOL = 1e-9, 1e-11


def _fields(record) -> list:
    """Every field of a step record but the (wall-clock) solve times."""
    out = [record.index, record.time]
    for r in record.robots:
        s = r.solve
        out += [r.name, r.state, r.torque, r.reference, r.distance, r.angle]
        out += [s.status, s.converged, s.iterations, s.residual, s.policy]
    return out


def _assert_same(a: list, b: list) -> None:
    """Bit for bit, for records of the same compiled code."""
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        for fa, fb in zip(_fields(ra), _fields(rb), strict=True):
            if isinstance(fa, np.ndarray):
                np.testing.assert_array_equal(fa, fb)
            else:
                assert fa == fb or (fa != fa and fb != fb), (fa, fb)


def _assert_close(loop: list, expected: list) -> None:
    """Within ``LOOP_RTOL``/``LOOP_ATOL`` for the numbers of the robots' motion and formation;
    names, statuses, convergence and policies exactly."""
    assert len(loop) == len(expected)
    for ra, rb in zip(loop, expected, strict=True):
        assert (ra.index, ra.time) == (rb.index, rb.time)
        for a, b in zip(ra.robots, rb.robots, strict=True):
            assert (a.name, a.solve.status, a.solve.converged, a.solve.policy) == (
                b.name,
                b.solve.status,
                b.solve.converged,
                b.solve.policy,
            )
            for field in ("state", "torque", "reference", "distance", "angle"):
                np.testing.assert_allclose(
                    getattr(a, field),
                    getattr(b, field),
                    rtol=LOOP_RTOL,
                    atol=LOOP_ATOL,
                    err_msg=f"step {ra.index}, {a.name}.{field}",
                )


@dataclass(frozen=True)
class _Warm:
    x: np.ndarray
    z: np.ndarray


def _robot_by_robot(scenario: Scenario, steps: int, solver: str | None = None) -> list:
    """The closed loop as its module docstring states it, one robot after the other, from the
    single-robot pieces and numpy formulas (``MPCController.prepare``/``apply``,
    ``Solver.solve``, ``robot.step``, ``formation.predict_leader``/``desired_poses``/
    ``measure``, ``trajectory.poses``): what ``ClosedLoop`` must compute."""
    from formcli.records import RobotStep, SolveRecord, StepRecord

    loop = ClosedLoop(scenario, solver=solver)  # its robots only; never stepped
    agents, dt, N = loop.agents, loop.dt, loop.horizon
    convention = scenario.formation.convention
    by_name = {a.name: a for a in agents}
    previous = {a.name: a.state[:3].copy() for a in agents}
    fleet = loop._safety  # the safety rows' constants (radii, limits, check steps)
    depth = {a.name: 0 if a.leader is None else None for a in agents}
    for a in agents:  # control order: every leader before its followers
        if a.leader is not None:
            depth[a.name] = depth[a.leader] + 1
    staged = loop._fleet.levels is not None
    plans: dict[str, np.ndarray | None] = {a.name: None for a in agents}  # last applied plan
    records = []
    for k in range(steps):
        robots, torques = [], []
        # where each robot will be as the others see it before it is solved: its last plan
        # shifted by one step and moved to where it is now, or its speed held
        seen = {}
        for a in agents:
            x, y, psi, u = a.state[:4]
            plan = plans[a.name]
            if plan is None:
                ahead = np.arange(1, N + 1) * dt
                seen[a.name] = np.column_stack(
                    [x + u * np.cos(psi) * ahead, y + u * np.sin(psi) * ahead]
                )
            else:
                shifted = np.vstack([plan[1:], 2 * plan[-1] - plan[-2]])
                seen[a.name] = shifted + (a.state[:2] - plan[0])
        solved_now: dict[str, np.ndarray] = {}
        for index, agent in enumerate(agents):
            if agent.leader is None:
                reference = scenario.leader_reference.poses((k + np.arange(N + 1)) * dt)
                distance = angle = np.nan
            else:
                lead = by_name[agent.leader].state[:3]
                if k == 0:  # a leader at the follower's own speed and turn rate
                    psi = lead[2] - dt * agent.state[4]
                    speed = agent.state[3]
                    before = lead - [dt * speed * np.cos(psi), dt * speed * np.sin(psi), 0]
                    before[2] = psi
                else:
                    before = previous[agent.leader]
                poses = np.vstack([lead, formation.predict_leader(lead, before, dt, N)])
                reference = formation.desired_poses(poses, agent.distance, agent.angle, convention)
                distance, angle = formation.measure(lead, agent.state[:3], convention)
            safety = None
            if fleet is not None:
                safety = _robot_safety(
                    fleet, index, agent, agents, k, seen, solved_now, depth, staged
                )
            ctl = agent.controller
            prediction = ctl.prepare(agent.state, reference[1:], safety)
            last = ctl.last_result
            warm = None
            if last is not None and agent.solver.supports_warm_start:
                if last.z.shape == (prediction.qp.p,) and np.all(np.isfinite(last.z)):
                    warm = _Warm(np.zeros(prediction.qp.n), last.z)
            result = agent.solver.solve(prediction.qp, warm_start=warm)
            assert result.converged
            prediction, result = _raised(scenario, agent.solver, prediction, result)
            tau = ctl.apply(prediction, result)
            # y0 + Phi v by the loop's own kernel: its sums differ from numpy's matmul in
            # the last bits, which move a saturated torque by the SDN's tolerance
            # (tests/model/test_mpc.py holds the kernel to y0 + Phi v)
            planned = np.empty((1, N, 2))
            plan_poses(
                prediction.y0[None], prediction.Phi[None], prediction.increments(result)[None],
                planned,
            )  # fmt: skip
            plans[agent.name] = solved_now[agent.name] = planned[0]
            torques.append(tau)
            robots.append(
                RobotStep(
                    name=agent.name,
                    state=agent.state.copy(),
                    torque=tau.copy(),
                    reference=reference[0].copy(),
                    distance=distance,
                    desired_distance=agent.distance,
                    angle=angle,
                    desired_angle=agent.angle,
                    solve=SolveRecord(
                        result.status,
                        result.converged,
                        result.iterations,
                        result.residual,
                        result.solve_time,
                        "",
                    ),
                )
            )
        records.append(StepRecord(index=k, time=k * dt, robots=tuple(robots)))
        for agent, tau in zip(agents, torques, strict=True):
            previous[agent.name] = agent.state[:3].copy()
            agent.state = step(agent.params, agent.state, tau, dt)
    return records


def _raised(scenario, solver, prediction, result):
    """The QP and answer of a plan that uses a safety slack, solved again with the slacks'
    weight in ``c`` ten times larger at a time, up to ``safety.max_penalty``, while the solver
    converges, a slack stays above 1e-9 and the last raise at least halved the largest slack
    (warm-started from the last multipliers)."""
    penalty, top = scenario.safety.penalty_range()
    start = prediction.du0.size
    columns = [start + i for i, kind in enumerate(prediction.slack_kinds) if kind != "output"]
    before = np.inf
    while penalty < top and columns and 1e-9 < np.max(result.x[columns]) < 0.5 * before:
        before = np.max(result.x[columns])
        penalty = min(10 * penalty, top)
        c = prediction.qp.c.copy()
        c[columns] = penalty
        raised = dataclasses.replace(prediction, qp=dataclasses.replace(prediction.qp, c=c))
        again = solver.solve(raised.qp, warm_start=_Warm(np.zeros(raised.qp.n), result.z))
        if not again.converged:
            break
        prediction, result = raised, again
    return prediction, result


def _robot_safety(fleet, index, agent, agents, k, seen, solved_now, depth, staged):
    """Robot ``index``'s safety rows' inputs as ``avoidance`` states them, by brute force:
    its nearest neighbours within the radius, each at the plan of this step when solved at
    an earlier level, else where the others see it (``seen``)."""
    from formcli.model.avoidance import StepSafety

    P = len(fleet.checks)
    others = np.zeros((1, fleet.neighbours, P, 2))
    need = np.full((1, fleet.neighbours), np.nan)
    split = np.ones((1, fleet.neighbours), dtype=bool)
    gaps = [
        (np.hypot(*(b.state[:2] - agent.state[:2])), j) for j, b in enumerate(agents) if j != index
    ]
    near = [j for d, j in sorted(gaps) if d <= fleet.radius][: fleet.neighbours]
    for slot, j in enumerate(near):
        b = agents[j]
        earlier = staged and depth[b.name] < depth[agent.name]
        path = solved_now[b.name] if earlier else seen[b.name]
        others[0, slot] = path[fleet.checks - 1]
        need[0, slot] = fleet.radii[index] + fleet.radii[j] + fleet.margin
        split[0, slot] = not earlier  # a plan that will change this step: half the gap each
    chosen = np.zeros((1, fleet.obstacle_rows), dtype=np.int64)  # (no obstacles here)
    return StepSafety(fleet, np.array([index]), k, others, need, split, chosen)


def _paper(**mpc) -> Scenario:
    data = copy.deepcopy(PAPER_DATA)
    data["mpc"].update(mpc)
    return Scenario.model_validate(data)


VARIANTS = {
    "paper": {},
    "hold": {"linearise": "hold"},
    "increment-limits": {"torque_increment_limits": {"min": [-0.01, -0.01], "max": [0.01, 0.01]}},
    "no-rows": {"torque_limits": {"min": [None, None], "max": [None, None]}},
    "output-limits": {"output_limits": {"min": [None, -10.0, None], "max": [None, 10.0, None]}},
    "soft-output-limits": {
        "output_limits": {"min": [None, -10.0, None], "max": [None, 10.0, None]},
        "soft_output_limits": {"penalty": 1e4},
    },
}


@pytest.mark.parametrize("mpc", VARIANTS.values(), ids=VARIANTS.keys())
def test_the_loop_is_the_robot_by_robot_loop(mpc):
    scenario = _paper(**mpc)
    loop = ClosedLoop(scenario)
    assert loop._fleet.sdn  # every robot's QP solved in one stacked call
    _assert_close(list(loop.run(120)), _robot_by_robot(scenario, 120))


def test_the_loop_with_another_solver_is_the_robot_by_robot_loop():
    scenario = _paper()
    _assert_close(
        list(ClosedLoop(scenario, solver="osqp").run(40)), _robot_by_robot(scenario, 40, "osqp")
    )


def test_the_loop_with_chained_followers_is_the_robot_by_robot_loop():
    scenario = Scenario.model_validate(yaml.safe_load((SCENARIOS / "grid100.yaml").read_text()))
    _assert_close(list(ClosedLoop(scenario).run(3)), _robot_by_robot(scenario, 3))


@pytest.mark.parametrize("mpc", VARIANTS.values(), ids=VARIANTS.keys())
def test_stacked_sdn_solve_is_the_one_by_one_solve_bit_for_bit(mpc):
    """``solve_stacked`` and ``solve`` both run ``sdn._implicit``: the same compiled code."""
    scenario = _paper(**mpc)
    one_by_one = ClosedLoop(scenario)
    for agent in one_by_one.agents:  # an instance's own solve is always called robot by robot
        agent.solver.solve = agent.solver.solve
    _assert_same(list(ClosedLoop(scenario).run(60)), list(one_by_one.run(60)))


@pytest.mark.parametrize("mpc", VARIANTS.values(), ids=VARIANTS.keys())
def test_on_qp_sees_every_robot_in_order_with_its_controllers_qp_bit_for_bit(mpc):
    """The loop's QPs and ``MPCController.prepare``'s are built by the same compiled call
    (``mpc.predict_many``), for a formation or for one robot."""
    seen = []
    before: dict[int, np.ndarray] = {}  # step -> every robot's predicted positions then

    def check(name: str, k: int, qp: QP, result) -> None:
        index = [a.name for a in loop.agents].index(name)
        agent = loop.agents[index]
        states = np.array([a.state for a in loop.agents])
        if k not in before:  # (the first robot's hook runs before any plan of step k is kept)
            before[k] = loop._predicted_positions(states)
        safety = loop._safety.step(k, states[:, :2], before[k], np.array([index]))
        alone = agent.controller.prepare(agent.state, loop.references()[index, 1:], safety).qp
        for field in ("W", "c", "E", "l", "h"):
            np.testing.assert_array_equal(getattr(qp, field), getattr(alone, field))
        seen.append((name, k))

    loop = ClosedLoop(_paper(**mpc), on_qp=check)
    list(loop.run(3))
    assert seen == [(name, k) for k in range(3) for name in ("leader", "follower1", "follower2")]


def test_a_non_finite_state_stops_the_run_after_the_robots_before_it():
    seen = []
    loop = ClosedLoop(_paper(), on_qp=lambda name, k, qp, result: seen.append((name, k)))
    loop.step()
    loop.agents[2].state[3] = np.nan
    with pytest.raises(NonFiniteValue) as info:
        loop.step()
    assert (info.value.robot, info.value.step) == ("follower2", 1)
    assert "state is not finite" in str(info.value)
    assert seen[3:] == [("leader", 1), ("follower1", 1)]  # concluded in control order


# ------------------------------------------------------------------------------ kernels

#: The kernels against numpy's formulas: the same arithmetic but numpy's transcendental
#: functions (and a dot product) round differently in the last place; poses of a few metres.
KERNEL_ATOL = 1e-12


def test_step_references_are_the_formation_formulas():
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
                    lead = states[leaders[b], :3]
                    if first:  # the leader at this follower's speed and turn rate
                        psi = lead[2] - dt * states[b, 4]
                        before = lead - dt * states[b, 3] * np.array([np.cos(psi), np.sin(psi), 0])
                        before[2] = psi
                    else:
                        before = previous[leaders[b]]
                    poses = np.vstack([lead, formation.predict_leader(lead, before, dt, horizon)])
                    expected = formation.desired_poses(poses, distances[b], angles[b], convention)
                    np.testing.assert_allclose(out[b], expected, rtol=0, atol=KERNEL_ATOL)
                    # the same bits alone (followers of one leader share its path)
                    only = np.full(count, -1)
                    only[b] = leaders[b]
                    alone = np.zeros_like(out)
                    formation.step_references(
                        states,
                        previous,
                        only,
                        distances,
                        angles,
                        formation.offset_angle(convention),
                        first,
                        dt,
                        alone,
                    )
                    np.testing.assert_array_equal(alone[b], out[b])
                np.testing.assert_array_equal(out[0], 0.0)  # a root's rows are left alone


def test_step_measures_are_measure():
    """``measure`` is ``step_measures`` of one pair: the same compiled code."""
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
    """Both are ``rollout.euler_step``: the same compiled code."""
    rng = np.random.default_rng(5)
    params = [RobotParams(), RobotParams(mass=3.0, wheel_radius=0.07, inertia=0.5)]
    consts = np.array([p.constants() for p in params])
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
    length = len(loop._tables[0])  # the root leader, first in control order
    records = list(loop.run(length + 5))
    assert len(loop._tables[0]) > length + 5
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


def test_solve_stacked_takes_float32_and_refuses_a_warm_start_of_another_size():
    """Its arrays are copied as float64 (the compiled kernel reads float64 only), and a
    warm start of the wrong size is an error, not a silent cold start."""
    qp = QP(W=np.eye(2), c=np.array([-2.0, 0.0]), E=np.array([[1.0, 0.0]]), l=[-np.inf], h=[1.0])
    sdn = get_solver("sdn")
    stacked = [a[None].astype(np.float32) for a in (qp.W, qp.c, qp.E, qp.l, qp.h)]
    (result,) = sdn.solve_stacked(*stacked, np.zeros(0))
    assert result.converged
    np.testing.assert_allclose(result.x, [1.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="z0 has 2 entries; 1 QP of 1 row needs 1"):
        sdn.solve_stacked(*stacked, np.zeros(2))


def test_trusted_qp_keeps_its_arrays():
    W, c, E = np.eye(2), np.ones(2), np.ones((1, 2))
    l, h = np.zeros(1), np.ones(1)
    qp = QP.trusted(W, c, E, l, h)
    assert qp.W is W and qp.c is c and qp.E is E and qp.l is l and qp.h is h
    assert (qp.n, qp.p) == (2, 1)
    with pytest.raises(AttributeError):
        qp.W = W  # frozen like any QP


def test_a_step_concluded_for_the_whole_fleet_is_the_step_concluded_robot_by_robot():
    """``_conclude_all`` (no hook: every robot at once on the fleet's arrays) against
    ``_conclude`` (a hook forces it, robot by robot) on a 21-robot grid whose avoidance rows
    and predicted positions are in use: the same records, torques and counts."""
    from paths import load_script

    from formcli.scenario import scenario_from_data

    data = load_script("examples/make_grid_formation.py").grid_formation(4, 5, 1.0)
    scenario = scenario_from_data(data).scenario
    batched = ClosedLoop(scenario)
    one_by_one = ClosedLoop(scenario, on_qp=lambda *args: None)
    a, b = list(batched.run(10)), list(one_by_one.run(10))
    for ra, rb in zip(a, b, strict=True):
        for fa, fb in zip(_fields(ra), _fields(rb), strict=True):
            if isinstance(fa, np.ndarray):  # (Phi @ v stacked or per robot: BLAS either way)
                np.testing.assert_allclose(fa, fb, rtol=LOOP_RTOL, atol=LOOP_ATOL)
            else:
                assert fa == fb or (fa != fa and fb != fb)
        np.testing.assert_allclose(_slacks(ra), _slacks(rb), rtol=0, atol=1e-12)
    sa, sb = batched.summary(), one_by_one.summary()
    assert sa["safety_slack"].keys() == sb["safety_slack"].keys()
    for kind, counts in sa["safety_slack"].items():
        assert counts["robot_steps"] == sb["safety_slack"][kind]["robot_steps"]
        assert counts["max"] == pytest.approx(sb["safety_slack"][kind]["max"], abs=1e-12)
    assert sa["soft_output_limits_exceeded"] == sb["soft_output_limits_exceeded"]
    np.testing.assert_allclose(
        batched._plans_xy, one_by_one._plans_xy, rtol=LOOP_RTOL, atol=LOOP_ATOL
    )


def _slacks(record) -> np.ndarray:
    kinds = ("speed", "turn", "robots", "obstacles")
    return np.array([[getattr(r.solve, f"{k}_slack") for k in kinds] for r in record.robots])


def test_the_fleet_arrays_of_a_step_are_its_records_and_the_predictions_are_made_when_read():
    """On the fast path a step carries its robots as arrays (``StepRecord.fleet``): the same
    numbers as its records, in their order; the step's QPs made on demand from the stacked
    arrays are those the solver was given (``StepQPs.stacked``)."""
    from paths import load_script

    from formcli.model.mpc import predict_many
    from formcli.scenario import scenario_from_data

    data = load_script("examples/make_grid_formation.py").grid_formation(2, 3, 1.0)
    loop = ClosedLoop(scenario_from_data(data).scenario)
    from dataclasses import fields

    from formcli.records import RobotStep, SolveRecord

    for record in loop.run(3):
        fleet = record.fleet
        assert fleet is not None and fleet.names == tuple(r.name for r in record.robots)
        for robot in record.robots:  # (made from the arrays when read: every field set)
            for made, cls in ((robot, RobotStep), (robot.solve, SolveRecord)):
                assert set(vars(made)) == {f.name for f in fields(cls)}
                assert cls(**vars(made)) == made
        for field in ("state", "torque", "reference"):
            np.testing.assert_array_equal(
                getattr(fleet, field), [getattr(r, field) for r in record.robots]
            )
        for field in ("distance", "desired_distance", "angle", "desired_angle"):
            np.testing.assert_array_equal(
                getattr(fleet, field), [getattr(r, field) for r in record.robots]
            )
    fleet = loop._fleet
    states = np.array([a.state for a in loop.agents])
    count = len(states)
    safety = loop._safety.step(
        loop.k, states[:, :2], loop._predicted_positions(states), np.arange(count)
    )
    for rows in (None, safety):  # (without the safety rows every QP has one shape)
        qps = predict_many(
            fleet.consts, fleet.settings, loop.dt, states,
            np.array([a.controller.u_prev for a in loop.agents]),
            np.array([a.controller.plan for a in loop.agents]),
            loop._references(states), rows,
        )  # fmt: skip
        made = qps.predictions
        assert made._items == [None] * count  # nothing made until read
        if qps.same_shape(count):
            stacked = qps.stacked(count)
            for i in (count - 1, 0, 2):
                qp = made[i].qp
                for name, array in zip("W c E l h".split(), stacked, strict=True):
                    np.testing.assert_array_equal(getattr(qp, name), array[i])
                assert made[i] is made[i] and made[i].slack_kinds == qps.slack_kinds
                np.testing.assert_array_equal(made[i].du0, qps.du0[i])
            assert sum(p is not None for p in made._items) == 3 and len(made[1:3]) == 2
        else:  # a QP per shape: each robot's own, of the columns its rows use
            for i, prediction in enumerate(made):
                assert prediction.qp.n == made._du0.shape[1] + len(prediction.slack_kinds)
                np.testing.assert_array_equal(prediction.y0, qps.y0[i])


def test_a_fleet_step_keeps_its_results_as_one_batch_read_when_asked():
    """The fast path makes no ``Result`` nor ``RobotStep`` a robot: the step's records are
    made from its arrays when read, each controller's last result is its row of the step's
    ``ResultBatch``, and the next step's warm starts are read from that batch as
    ``_warm_starts`` reads them from the results, but for a row that is not finite: that
    one is left as it is, where ``_warm_starts`` zeroes it, and the SDN starts it cold, as
    from zeros (``tests/solvers/test_sdn.py``)."""
    from formcli.solvers import ResultBatch

    from formcli.loop.closed_loop import _last_multipliers, _warm_starts
    from formcli.records import RobotSteps

    loop = ClosedLoop(_paper())
    loop.step()
    record = loop.step()
    assert isinstance(record.robots, RobotSteps) and record.fleet is not None
    controllers = [a.controller for a in loop.agents]
    held = loop._held["last_result"]
    batch = held.array
    assert isinstance(batch, ResultBatch) and len(batch) == len(controllers) and held.whole
    assert batch._items.count(None) == len(batch)  # (no Result made yet)
    rows = batch.z.shape[1]
    fast = _last_multipliers(held, loop.agents, rows)
    np.testing.assert_array_equal(fast, batch.z)
    batch.z[1, 0] = np.nan
    fast = _last_multipliers(held, loop.agents, rows)
    results = [c.last_result for c in controllers]  # (each made from its row now)
    assert held.whole  # (reading a value leaves it the row)
    assert results[2] is batch[2] and results[2].iterations == batch.iterations[2]
    slow = _warm_starts(results, rows)
    finite = np.isfinite(fast).all(axis=1)
    assert finite.tolist() == [True] + [False] + [True] * (len(batch) - 2)
    np.testing.assert_array_equal(fast[finite], slow[finite])
    assert np.isnan(fast[1, 0]) and not slow[1].any() and fast[0].any() == batch.z[0].any()
    for robot, name in zip(record.robots, record.fleet.names, strict=True):
        assert robot.name == name and robot.solve.status == "solved"


def test_a_step_of_one_shape_is_solved_from_the_block_its_qps_were_written_into(monkeypatch):
    """The loop's QPs with safety rows are written into one ``pack_stacked`` block; the step
    hands that block to ``SDNSolver.solve_packed`` (no search for it from the views, no
    ``solve_stacked``), and the answers are those of ``solve_stacked`` of the views, to the
    bit."""
    from formcli.solvers.problem import stacked_block
    from formcli.solvers.sdn import SDNSolver

    seen = []
    packed = SDNSolver.solve_packed

    def solve_packed(self, block, n, p, z0, start=None):
        seen.append((block.copy(), n, p, np.array(z0, copy=True)))
        return packed(self, block, n, p, z0, start)

    def solve_stacked(*args, **kwargs):
        raise AssertionError("solve_stacked called")

    loop = ClosedLoop(_paper())
    monkeypatch.setattr(SDNSolver, "solve_packed", solve_packed)
    monkeypatch.setattr(SDNSolver, "solve_stacked", solve_stacked)
    on_qp = []
    loop.on_qp = lambda name, k, qp, result: on_qp.append((qp, result))
    for _ in range(3):
        loop.step()
    assert len(seen) == 3
    monkeypatch.undo()
    block, n, p, z0 = seen[-1]
    robots = len(loop.agents)
    assert block.shape[0] == robots and p > 2 * n  # (the safety rows are in)
    qps = [qp for qp, _ in on_qp[-robots:]]
    views = [np.stack([getattr(q, f) for q in qps]) for f in ("W", "c", "E", "l", "h")]
    again = get_solver("sdn").solve_stacked(*views, z0)
    for (_, result), x in zip(on_qp[-robots:], again.x, strict=True):
        np.testing.assert_array_equal(result.x, x)
    assert stacked_block(*views) is None  # (copies: not the block, solved apart)


def test_a_solve_replaced_in_the_middle_of_a_run_is_called_for_its_robot():
    """The fleet's one call stands only while no ``SDNSolver`` instance has its own
    ``solve``; once one has (here after two steps, in a process where none had), that
    robot's solve is called at every step."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        f"""
        import yaml
        from formcli.loop.closed_loop import ClosedLoop
        from formcli.scenario import Scenario
        from formcli.solvers.sdn import SDNSolver

        text = open({str(SCENARIOS / "grid100.yaml")!r}).read()
        loop = ClosedLoop(Scenario.model_validate(yaml.safe_load(text)))
        assert loop._fleet.sdn and not SDNSolver.solve_replaced_anywhere
        list(loop.run(2))
        solver = loop.agents[7].solver
        calls = []
        own = solver.solve
        def counted(qp, warm_start=None):
            calls.append(qp.n)
            return own(qp, warm_start)
        solver.solve = counted
        assert SDNSolver.solve_replaced_anywhere
        list(loop.run(3))
        print(len(calls))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["3"]


def test_a_fleet_whose_qps_have_several_slack_patterns_is_solved_as_robot_by_robot(
    monkeypatch,
):
    """Followers started off their slots: the QPs of a step leave out different safety
    slacks (several shapes, solved by shape from ``predict_many``'s groups) and some plans
    use a slack (their QPs raised and solved again, by shape); all of it gives the numbers,
    iterations and slacks of each robot's QP solved on its own, bit for bit."""
    from paths import load_script

    import formcli.loop.closed_loop as closed_loop

    data = load_script("examples/make_grid_formation.py").grid_formation(5, 5, 4.0)
    for i, robot in enumerate(data["robots"][1:]):  # (0.5 m off, in turn all around)
        start = robot["initial_state"]
        start["x"] += 0.5 * np.cos(2.4 * i)
        start["y"] += 0.5 * np.sin(2.4 * i)
    scenario = Scenario.model_validate(data)
    fleet, one_by_one = ClosedLoop(scenario), ClosedLoop(scenario)
    for agent in one_by_one.agents:  # (an instance's own solve: every QP solved alone)
        agent.solver.solve = agent.solver.solve
    patterns = []  # (the slack patterns of each step's QPs)
    original = closed_loop.predict_many

    def counted(*args, **kwargs):
        qps = original(*args, **kwargs)
        patterns.append(len(qps.predictions._groups))
        return qps

    users = closed_loop._safety_slack_users

    def checked_users(qps, solved):  # (read from the groups: as answer by answer)
        found = users(qps, solved)
        assert found == [
            j for j, r in enumerate(solved) if closed_loop._uses_safety_slack(qps.predictions[j], r)
        ]
        return found

    monkeypatch.setattr(closed_loop, "predict_many", counted)
    monkeypatch.setattr(closed_loop, "_safety_slack_users", checked_users)
    a = list(fleet.run(60))
    monkeypatch.undo()
    b = list(one_by_one.run(60))
    assert max(patterns) >= 3 and fleet.penalty_raises >= 5  # (what this test is about)
    assert fleet.penalty_raises == one_by_one.penalty_raises
    _assert_same(a, b)
    for ra, rb in zip(a, b, strict=True):
        for x, y in zip(ra.robots, rb.robots, strict=True):
            slacks = ("speed_slack", "turn_slack", "robots_slack", "obstacles_slack")
            assert [getattr(x.solve, s) for s in slacks] == [getattr(y.solve, s) for s in slacks]
