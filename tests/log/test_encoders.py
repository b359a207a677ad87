"""Tests of formcli.log.encoders' fleet-at-once paths (columns, records, fleet, events): each
writes what the robot-by-robot code writes, byte for byte or event for event."""

from __future__ import annotations

import math
import random

import numpy as np
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from log_records import make_info

from formcli.log.encoders.columns import StepColumns
from formcli.log.encoders.events import EventEncoder
from formcli.log.encoders.fleet import FleetEncoder, points_bytes
from formcli.log.encoders.records import RobotRecords, StepRecords
from formcli.records import RobotInfo, RobotStep, SolveRecord, StepRecord

AWKWARD = [0.0, -0.0, math.nan, math.inf, 1e-300, -2.5, 3.141592653589793, 1e17]
"""Values protobuf writes differently: +0.0 is left out, -0.0 and NaN are written."""


def _robot(rng: random.Random, name: str) -> RobotStep:
    def value() -> float:
        return rng.choice(AWKWARD) if rng.random() < 0.4 else rng.uniform(-5, 5)

    return RobotStep(
        name=name,
        state=np.array([value() for _ in range(5)]),
        torque=np.array([value(), value()]),
        reference=np.array([value() for _ in range(3)]),
        distance=value(),
        desired_distance=value(),
        angle=value(),
        desired_angle=value(),
        solve=SolveRecord(
            status=rng.choice(["solved", "max_iter", "", "skipped"]),
            converged=rng.random() < 0.7,
            iterations=rng.choice([0, 1, 127, 128, 5000]),
            residual=value(),
            solve_time=value(),
            policy=rng.choice(["", "", "hold", "fallback:osqp"]),
            speed_slack=rng.choice([0.0, 0.25]),
            turn_slack=rng.choice([0.0, -0.0, 1e-3]),
            robots_slack=rng.choice([0.0, 2.0]),
            obstacles_slack=rng.choice([0.0, 0.5]),
        ),
    )


def _step(index: int, robots: int, seed: int) -> StepRecord:
    rng = random.Random(seed)
    return StepRecord(
        index=index,
        time=index * 0.05,
        robots=tuple(_robot(rng, f"r{i}") for i in range(robots)),
    )


def test_step_records_are_the_robot_records_byte_for_byte() -> None:
    names = [f"r{i}" for i in range(200)]
    reader = StepColumns(names)
    encoder = StepRecords()
    for index in (0, 1, 300):
        step = _step(index, len(names), seed=index)
        states, solvers, derived = encoder.encode(index, step.time, reader.columns(step))
        for robot, state, solver, error in zip(
            step.robots, states, solvers, derived["error"], strict=True
        ):
            out: list = []
            expected = RobotRecords(robot.name).encode(robot, index, step.time, out)
            assert (state, solver) == (out[0][1], out[1][1]), robot
            assert error == expected[6] or (math.isnan(error) and math.isnan(expected[6]))


def test_columns_follow_the_step_order_and_refuse_unknown_robots() -> None:
    reader = StepColumns(["a", "b", "c"])
    step = _step(2, 3, seed=1)
    step = StepRecord(
        index=2,
        time=0.1,
        robots=tuple(
            RobotStep(**{**r.__dict__, "name": n}) for r, n in zip(step.robots, "cab", strict=True)
        ),
    )
    columns = reader.columns(step)
    assert columns.at.tolist() == [2, 0, 1]
    np.testing.assert_array_equal(
        reader.in_run_order(columns.state, columns.at)[2], step.robots[0].state
    )
    lacking = StepRecord(index=3, time=0.15, robots=step.robots[:1])
    assert np.isnan(reader.in_run_order(reader.columns(lacking).state, [2])[0]).all()
    unknown = StepRecord(
        index=4, time=0.2, robots=(RobotStep(**{**step.robots[0].__dict__, "name": "zz"}),)
    )
    try:
        reader.columns(unknown)
    except KeyError as exc:
        assert "'zz' is not in the run info" in str(exc)
    else:  # pragma: no cover
        raise AssertionError("an unknown robot was read")


def test_scene_points_decode_as_protobufs_own_points() -> None:
    x, y = np.array([0.0, -0.0, 1.5, -2.25]), np.array([3.0, 0.0, math.inf, 1e-9])
    line = LinePrimitive.FromString(points_bytes(x, y, 0.05))
    expected = [Point3(x=a, y=b, z=0.05) for a, b in zip(x.tolist(), y.tolist(), strict=True)]
    assert list(line.points) == expected


def test_the_fleet_scene_is_the_scene_protobuf_builds() -> None:
    info = make_info()
    encoder = FleetEncoder(info)
    step = _step(4, 3, seed=3)
    step = StepRecord(
        index=4,
        time=0.2,
        robots=tuple(
            RobotStep(**{**r.__dict__, "name": i.name, "state": np.array([1.0, 2.0, 0.5, 0, 0])})
            for r, i in zip(step.robots, info.robots, strict=True)
        ),
    )
    _, scene = encoder.encode(step, 12, 345)
    decoded = SceneUpdate.FromString(scene)
    assert [e.id for e in decoded.entities] == ["fleet/leaders", "fleet/followers"]
    for entity, count in zip(decoded.entities, (1, 2), strict=True):
        assert (entity.timestamp.seconds, entity.timestamp.nanos) == (12, 345)
        assert entity.frame_id == "world" and len(entity.lines) == 1
        line = entity.lines[0]
        assert line.type == LinePrimitive.LINE_LIST and len(line.points) == 2 * count
        tip = line.points[1]
        assert (tip.x, tip.y, tip.z) == (1.0 + 0.2 * math.cos(0.5), 2.0 + 0.2 * math.sin(0.5), 0.05)


def test_a_fleet_encoders_steps_are_each_its_own_values() -> None:
    """One encoder over steps whose statuses, policies and shown robots change and repeat:
    each step's ``/fleet`` strings and ``/scene`` segments are its own (the encoder keeps
    the last strings' bytes and the segments' array between steps)."""
    from formcli.log import schema

    info = make_info()
    names = [r.name for r in info.robots]
    encoder = FleetEncoder(info)
    for index, seed in enumerate([1, 1, 2, 3, 3, 4, 1]):
        step = _step(index, len(names), seed=seed)
        hidden = seed % 3  # (robot 0 to 2 not shown: a NaN position, at seeds 1 and 4 none)
        robots = []
        for i, (robot, name) in enumerate(zip(step.robots, names, strict=True)):
            state = np.array([i + 1.0, 2.0 * seed, 0.5, 0.0, 0.0])
            if seed in (2, 3) and i == hidden:
                state[0] = math.nan
            robots.append(RobotStep(**{**robot.__dict__, "name": name, "state": state}))
        step = StepRecord(index=index, time=index * 0.05, robots=tuple(robots))
        data, scene = encoder.encode(step, index, 0)
        decoded = schema.FleetStep.FromString(data)
        assert list(decoded.status) == [r.solve.status for r in robots]
        assert list(decoded.policy) == [r.solve.policy for r in robots]
        points = [line.points for e in SceneUpdate.FromString(scene).entities for line in e.lines]
        shown = [r for r in robots if math.isfinite(r.state[0])]
        starts = [(p.x, p.y) for group in points for p in group[::2]]
        assert sorted(starts) == sorted((r.state[0], r.state[1]) for r in shown)


def test_the_events_of_a_fleet_at_once_are_those_robot_by_robot() -> None:
    limits = ([-1.0, -1.0], [1.0, 1.0])
    one, fleet = EventEncoder(limits), EventEncoder(limits)
    names = [f"r{i}" for i in range(60)]
    reader = StepColumns(names)
    said_one, said_fleet = [], []
    for index in range(30):
        rng = random.Random(index)
        robots = []
        for name in names:  # torques about the limits, some steps not converged or held
            robot = _robot(rng, name)
            torque = np.array([rng.choice([-1.0, 0.2, 1.0, 1.5]), rng.choice([-2.0, 0.0, 1.0])])
            robots.append(RobotStep(**{**robot.__dict__, "torque": torque}))
        rng.shuffle(robots)  # (a control order that is not the run info's)
        step = StepRecord(index=index, time=index * 0.05, robots=tuple(robots))
        for robot in step.robots:
            tau_r, tau_l = robot.torque.tolist()
            one.robot(said_one, robot, index, step.time, tau_r, tau_l, robot.solve.policy)
        c = reader.columns(step)
        fleet.fleet(said_fleet, step, c.torque, c.converged, c.policy, c.at, len(names))
    assert len(said_one) > 100
    assert [(e.level, e.name, e.message) for e in said_fleet] == [
        (e.level, e.name, e.message) for e in said_one
    ]


def test_no_limit_events_without_limits() -> None:
    encoder = EventEncoder(None)
    info_names = [RobotInfo(f"r{i}", "follower", "r0", 1, 1, 1, 1).name for i in range(5)]
    step = _step(1, 5, seed=9)
    c = StepColumns(info_names).columns(step)
    said: list = []
    encoder.fleet(said, step, c.torque, c.converged, c.policy, c.at, 5)
    expected: list = []
    for robot in step.robots:
        tau_r, tau_l = robot.torque.tolist()
        EventEncoder(None).robot(expected, robot, 1, step.time, tau_r, tau_l, robot.solve.policy)
    assert [e.message for e in said] == [e.message for e in expected]
    assert not [e for e in said if "limit" in e.message]


def test_columns_take_the_loops_own_arrays_of_a_step_when_it_gives_them() -> None:
    """A step the loop concluded at once carries its arrays (``StepRecord.fleet``): the
    columns are those arrays, the same numbers as read from the records; arrays of another
    size of fleet are not taken."""
    from dataclasses import fields, replace

    from formcli.records import FleetArrays

    step = _step(3, 40, seed=4)
    reader = StepColumns([r.name for r in step.robots])
    from_records = reader.columns(step)
    given = replace(step, fleet=FleetArrays.of(step.robots))
    from_arrays = reader.columns(given)
    assert from_arrays.state is given.fleet.state
    names = [f.name for f in fields(from_arrays)]
    assert len(names) == 18  # at, 7 motion arrays, 10 of the solver
    for name in names:
        np.testing.assert_array_equal(getattr(from_arrays, name), getattr(from_records, name))
    other = replace(step, fleet=FleetArrays.of(step.robots[:5]))  # not the step's robots
    again = reader.columns(other)
    assert not np.shares_memory(again.state, other.fleet.state)
    np.testing.assert_array_equal(again.torque, from_records.torque)


def test_varints_are_protobufs_own() -> None:
    """``primitives.varint`` (one-byte values from a table, longer ones built) as protobuf
    writes them, on each side of every byte boundary."""
    from google.protobuf.internal.encoder import _VarintBytes

    from formcli.log.encoders.primitives import varint

    values = [0, 1, 0x7F, 0x80, 0x3FFF, 0x4000, 2**31, 2**35 - 1, 2**63 - 1]
    for value in values + list(range(0, 400, 7)):
        assert varint(value) == _VarintBytes(value), value
