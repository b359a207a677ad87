"""``FleetEncoder.encode``'s ``formcli.FleetStep`` of any step: protobuf's wire format, every
field the column it names, robots the step lacks filled as ``StepColumns.in_run_order``
fills them, varints of any size."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from paths import PAPER

from formcli.log import schema
from formcli.log.encoders.columns import FleetColumns
from formcli.log.encoders.fleet import FleetEncoder
from formcli.log.encoders.records import robot_step_fields
from formcli.log.run_info import run_info
from formcli.loop.closed_loop import ClosedLoop
from formcli.scenario import read_scenario

RUN = 10  # robots of the run (the message's arrays)
COPIED = ["x", "y", "psi", "u", "omega", "tau_r", "tau_l", "ref_x", "ref_y", "ref_psi"]
COPIED += ["distance", "desired_distance", "residual"]
DERIVED = ["distance_error", "angle_deg", "desired_angle_deg", "angle_error_deg"]
DERIVED += ["tracking_error", "solve_time_ms"]
SLACKS = ["speed_slack_mps", "turn_slack_radps", "robots_slack_m", "obstacles_slack_m"]


def _encoder(robots: int) -> FleetEncoder:
    """A fleet encoder whose run has ``robots`` robots (the paper's, renamed and repeated)."""
    file = read_scenario(PAPER)
    info = run_info(file.scenario, file.text, file.path, ClosedLoop(file.scenario), 1)
    robot = info.robots[0]
    many = [replace(robot, name=f"r{i}", leader=None if i == 0 else "r0") for i in range(robots)]
    return FleetEncoder(replace(info, robots=many))


def _columns(at: np.ndarray, seed: int) -> FleetColumns:
    """Random columns of ``len(at)`` robots going to ``at``, with NaN, infinities, -0.0 and
    angles far past a turn among them."""
    rng = np.random.default_rng(seed)
    count = len(at)

    def numbers(*shape: int) -> np.ndarray:
        values = rng.normal(scale=10.0, size=shape)
        flat = values.reshape(-1)
        flat[rng.integers(0, flat.size, 3)] = [np.nan, np.inf, -0.0]
        return values

    return FleetColumns(
        at=at,
        state=numbers(count, 5),
        torque=numbers(count, 2),
        reference=numbers(count, 3),
        distance=numbers(count),
        desired_distance=numbers(count),
        angle=numbers(count) * 10,
        desired_angle=numbers(count),
        residual=np.abs(numbers(count)),
        solve_time=np.abs(numbers(count)) * 1e-4,
        speed_slack=np.abs(numbers(count)),
        turn_slack=np.abs(numbers(count)),
        robots_slack=np.abs(numbers(count)),
        obstacles_slack=np.abs(numbers(count)),
        converged=rng.random(count) < 0.5,
        iterations=np.resize(np.array([0, 127, 128, 300, 2**40, 1, 16383, 16384]), count),
        status=[f"s{i % 3}" for i in range(count)],
        policy=["" if i % 2 else "hold" for i in range(count)],
    )


def _expected(c: FleetColumns) -> dict[str, np.ndarray]:
    """The message's arrays, by numpy: the columns in run order (NaN, 0.0 for a slack and 0
    for a count where the step lacks a robot), the derived fields ``robot_step_fields``'."""

    def in_run(values: np.ndarray, fill: float = np.nan) -> np.ndarray:
        out = np.full((RUN, *values.shape[1:]), fill, dtype=values.dtype)
        out[c.at] = values
        return out

    robots = SimpleNamespace(
        state=in_run(c.state),
        torque=in_run(c.torque),
        reference=in_run(c.reference),
        distance=in_run(c.distance),
        desired_distance=in_run(c.desired_distance),
        angle=in_run(c.angle),
        desired_angle=in_run(c.desired_angle),
    )
    with np.errstate(invalid="ignore"):
        tracking = np.hypot(*(robots.state[:, :2] - robots.reference[:, :2]).T)
    out = robot_step_fields(robots, tracking)
    out.update(
        residual=in_run(c.residual),
        solve_time_ms=in_run(c.solve_time) * 1e3,
        speed_slack_mps=in_run(c.speed_slack, 0.0),
        turn_slack_radps=in_run(c.turn_slack, 0.0),
        robots_slack_m=in_run(c.robots_slack, 0.0),
        obstacles_slack_m=in_run(c.obstacles_slack, 0.0),
        converged=in_run(c.converged, False),
        iterations=in_run(c.iterations, 0),
    )
    return out


@pytest.mark.parametrize(
    "at", [np.arange(RUN), np.array([7, 2, 9, 0, 4, 5, 1, 3, 8, 6]), np.array([9, 0, 4, 6, 1])]
)
def test_the_fleet_message_holds_every_column_where_its_robot_goes(at) -> None:
    c = _columns(at, seed=len(at) + int(at[0]))
    encoder = _encoder(RUN)
    data, _ = encoder.encode(SimpleNamespace(index=300, time=15.0), 0, 0, c)
    decoded = schema.FleetStep.FromString(data)
    again = schema.FleetStep(step=decoded.step, time=decoded.time)
    for name, _ in schema.FLEET_STEP_FIELDS[2:]:
        getattr(again, name).extend(getattr(decoded, name))
    assert again.SerializeToString() == data  # (protobuf's own bytes for these values)
    assert (decoded.step, decoded.time) == (300, 15.0)
    expected = _expected(c)
    for name in COPIED + SLACKS + ["converged", "iterations"]:
        got = np.array(getattr(decoded, name), dtype=expected[name].dtype)
        np.testing.assert_array_equal(got, expected[name], err_msg=name)
        if name in COPIED:  # the same bits: -0.0 stays -0.0
            np.testing.assert_array_equal(np.signbit(got), np.signbit(expected[name]), name)
    for name in DERIVED:  # (the same ufuncs, some written in place: within rounding)
        np.testing.assert_allclose(
            np.array(getattr(decoded, name)), expected[name], rtol=1e-14, atol=0, err_msg=name
        )
    status = [""] * RUN
    for i, text in zip(at.tolist(), c.status, strict=True):
        status[i] = text
    assert list(decoded.status) == status
    # the same step again: the strings' bytes kept, the same message
    assert encoder.encode(SimpleNamespace(index=300, time=15.0), 0, 0, c)[0] == data


def test_a_fleet_message_of_no_robots_has_its_step_and_time_alone() -> None:
    at = np.zeros(0, np.int64)
    c = _columns(np.arange(1), seed=1)
    empty = FleetColumns(
        at=at,
        **{name: value[:0] for name, value in vars(c).items() if name != "at"},
    )
    data, _ = _encoder(0).encode(SimpleNamespace(index=3, time=0.5), 0, 0, empty)
    decoded = schema.FleetStep.FromString(data)
    assert (decoded.step, decoded.time, list(decoded.x), list(decoded.status)) == (3, 0.5, [], [])
    assert data == schema.FleetStep(step=3, time=0.5).SerializeToString()
