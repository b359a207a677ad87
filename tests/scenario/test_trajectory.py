"""Tests of formcli.scenario.trajectory: the leader reference types."""

from __future__ import annotations

import numpy as np
import pytest
from cli_helpers import invoke
from pydantic import TypeAdapter, ValidationError

from formcli.records import wrap
from formcli.scenario.trajectory import (
    Circle,
    LeaderReference,
    StraightLine,
    StraightQuadratic,
    Waypoints,
)

ALL = [
    StraightQuadratic(),
    StraightLine(heading_deg=30.0, speed=0.7),
    Circle(radius=3.0, speed=1.5),
    Circle(clockwise=True),
    Waypoints(points=[(0, 0), (2, 0), (2, 3), (-1, 3)], speed=0.8),
]


@pytest.mark.parametrize("ref", ALL, ids=lambda r: r.type)
@pytest.mark.parametrize("k", [1, 7, 400])
def test_poses_shape(ref, k):
    t = np.linspace(0.0, 20.0, k)
    out = ref.poses(t)
    assert out.shape == (k, 3)
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("ref", ALL, ids=lambda r: r.type)
def test_discriminated_union_round_trip(ref):
    adapter = TypeAdapter(LeaderReference)
    again = adapter.validate_python(ref.model_dump())
    assert type(again) is type(ref) and again == ref


# ------------------------------------------------------------------ straight_quadratic


def test_straight_quadratic_path():
    ref = StraightQuadratic(start=(1.0, 2.0), speed_x=1.0, curve_start_x=5.0, curvature=0.00625)
    t = np.linspace(0.0, 30.0, 3001)
    x, y, psi = ref.poses(t).T
    np.testing.assert_allclose(x, 1.0 + t, atol=1e-12)
    before = x <= 5.0
    np.testing.assert_allclose(y[before], 2.0, atol=0)
    np.testing.assert_allclose(psi[before], 0.0, atol=0)
    after = ~before
    np.testing.assert_allclose(y[after], 2.0 + 0.00625 * (x[after] - 5.0) ** 2, rtol=1e-12)
    np.testing.assert_allclose(psi[after], np.arctan(2 * 0.00625 * (x[after] - 5.0)), atol=1e-12)


@pytest.mark.parametrize(("a", "speed_x"), [(0.00625, 1.0), (0.02, 0.5), (0.01, 2.0)])
def test_straight_quadratic_peak_turn_rate(a, speed_x):
    ref = StraightQuadratic(speed_x=speed_x, curve_start_x=3.0, curvature=a)
    dt = 1e-3
    t = np.arange(0.0, 40.0, dt)
    psi = ref.poses(t)[:, 2]
    rate = np.diff(psi) / dt
    assert rate.max() == pytest.approx(2 * a * speed_x, rel=1e-3)
    assert rate.min() >= -1e-12  # turns one way only


def test_straight_quadratic_prototype_hint():
    """docs/DESIGN.md §5: a = 0.00625 at 1 m/s along x peaks at 0.0125 rad/s."""
    dt = 1e-3
    t = np.arange(0.0, 20.0, dt)
    psi = StraightQuadratic().poses(t)[:, 2]
    assert (np.diff(psi) / dt).max() == pytest.approx(0.0125, rel=1e-3)


def test_straight_quadratic_speed_grows_on_curve():
    ref = StraightQuadratic()
    dt = 1e-3
    t = np.arange(0.0, 20.0, dt)
    xy = ref.poses(t)[:, :2]
    speed = np.hypot(*np.diff(xy, axis=0).T) / dt
    np.testing.assert_allclose(speed[: int(4.9 / dt)], 1.0, rtol=1e-9)
    assert np.all(np.diff(speed[int(5.1 / dt) :]) > 0)


# ------------------------------------------------------------------------------ line


@pytest.mark.parametrize("heading_deg", [0.0, 30.0, -135.0, 180.0])
def test_line(heading_deg):
    ref = StraightLine(start=(1.0, -2.0), heading_deg=heading_deg, speed=0.7)
    t = np.linspace(0.0, 10.0, 11)
    out = ref.poses(t)
    psi = np.deg2rad(heading_deg)
    np.testing.assert_allclose(out[:, 0], 1.0 + 0.7 * t * np.cos(psi), atol=1e-12)
    np.testing.assert_allclose(out[:, 1], -2.0 + 0.7 * t * np.sin(psi), atol=1e-12)
    np.testing.assert_allclose(out[:, 2], psi, atol=0)


# ---------------------------------------------------------------------------- circle


@pytest.mark.parametrize("clockwise", [False, True])
@pytest.mark.parametrize("start_angle_deg", [-90.0, 0.0, 135.0])
def test_circle(clockwise, start_angle_deg):
    ref = Circle(
        center=(1.0, 2.0),
        radius=3.0,
        speed=1.5,
        start_angle_deg=start_angle_deg,
        clockwise=clockwise,
    )
    dt = 1e-2
    t = np.arange(0.0, 40.0, dt)  # over three laps
    x, y, psi = ref.poses(t).T
    np.testing.assert_allclose(np.hypot(x - 1.0, y - 2.0), 3.0, rtol=1e-12)
    theta0 = np.deg2rad(start_angle_deg)
    np.testing.assert_allclose([x[0], y[0]], [1 + 3 * np.cos(theta0), 2 + 3 * np.sin(theta0)])
    # speed and direction of travel
    v = np.diff(np.column_stack([x, y]), axis=0) / dt
    np.testing.assert_allclose(np.hypot(*v.T), 1.5, rtol=1e-5)
    mid = 0.5 * (psi[1:] + psi[:-1])
    np.testing.assert_allclose(v / 1.5, np.column_stack([np.cos(mid), np.sin(mid)]), atol=1e-5)
    # heading tangent: perpendicular to the radius
    radial = np.column_stack([x - 1.0, y - 2.0])
    tangent = np.column_stack([np.cos(psi), np.sin(psi)])
    np.testing.assert_allclose(np.sum(radial * tangent, axis=1), 0.0, atol=1e-9)
    # continuous, monotonic heading, turning at speed / radius
    rate = np.diff(psi) / dt
    sign = -1.0 if clockwise else 1.0
    np.testing.assert_allclose(rate, sign * 1.5 / 3.0, rtol=1e-9)
    assert abs(psi[-1] - psi[0]) > 4 * np.pi  # not wrapped
    assert -np.pi < psi[0] <= np.pi


def test_circle_batches_agree_modulo_full_turns():
    ref = Circle(start_angle_deg=0.0, radius=2.0)
    t = np.linspace(0.0, 30.0, 301)
    whole = ref.poses(t)
    for start in (0, 37, 150, 300):
        part = ref.poses(t[start:])
        np.testing.assert_allclose(part[:, :2], whole[start:, :2], atol=1e-12)
        np.testing.assert_allclose(wrap(part[:, 2] - whole[start:, 2]), 0.0, atol=1e-12)


# ------------------------------------------------------------------------- waypoints


def test_waypoints_passes_through_points_and_stops():
    pts = [(0.0, 0.0), (2.0, 0.0), (2.0, 3.0), (-1.0, 3.0)]
    ref = Waypoints(points=pts, speed=0.5)
    arrivals = np.array([0.0, 2.0, 5.0, 8.0]) / 0.5
    out = ref.poses(arrivals)
    np.testing.assert_allclose(out[:, :2], pts, atol=1e-12)
    # heading of the current segment
    t = np.array([1.0, 3.0, 5.0, 9.0, 11.0, 15.0])
    np.testing.assert_allclose(
        ref.poses(t)[:, 2], [0.0, 0.0, np.pi / 2, np.pi / 2, np.pi, np.pi], atol=1e-12
    )
    # halfway along the second segment
    np.testing.assert_allclose(ref.poses(np.array([7.0]))[0, :2], [2.0, 1.5], atol=1e-12)
    # stops at the last point with the last heading
    late = ref.poses(np.array([16.0, 20.0, 100.0]))
    np.testing.assert_allclose(late, np.tile([-1.0, 3.0, np.pi], (3, 1)), atol=1e-12)
    # before t = 0 it waits at the first point
    np.testing.assert_allclose(ref.poses(np.array([-1.0]))[0], [0.0, 0.0, 0.0], atol=1e-12)


def test_waypoints_constant_speed_and_unwrapped_heading():
    # turning left all the way round: headings 0, 90, 180, 270 deg, unwrapped
    pts = [(0, 0), (1, 0), (1, 1), (0, 1), (0, 0), (1, 0)]
    ref = Waypoints(points=pts, speed=1.0)
    dt = 1e-3
    t = np.arange(0.0, 5.0, dt)
    out = ref.poses(t)
    speed = np.hypot(*np.diff(out[:, :2], axis=0).T) / dt
    np.testing.assert_allclose(speed, 1.0, rtol=1e-6)
    assert np.all(np.diff(out[:, 2]) >= 0)
    assert out[-1, 2] == pytest.approx(2 * np.pi)


@pytest.mark.parametrize("points", [[(0, 0)], [(0, 0), (0, 0)], [(0, 0), (1, 1), (1, 1), (2, 2)]])
def test_waypoints_invalid(points):
    with pytest.raises(ValidationError):
        Waypoints(points=points)


def test_references_reject_unknown_keys_and_non_finite():
    with pytest.raises(ValidationError):
        StraightLine(speed=1.0, sped=2.0)
    with pytest.raises(ValidationError):
        Circle(radius=float("inf"))
    with pytest.raises(ValidationError):
        StraightQuadratic(speed_x=0.0)


def test_rounded_waypoints_turn_on_arcs_of_the_radius():
    ref = Waypoints(points=[(0, 0), (10, 0), (10, 10)], speed=1.0, turn_radius=2.0)
    dt = 1e-3
    out = ref.poses(np.arange(0.0, 20.0, dt))
    speed = np.hypot(*np.diff(out[:, :2], axis=0).T) / dt
    np.testing.assert_allclose(speed[: int(16.0 / dt)], 1.0, rtol=1e-6)  # before the end
    turn = np.diff(out[:, 2]) / dt
    assert np.max(turn) == pytest.approx(1.0 / 2.0, rel=1e-6)  # speed / radius
    assert np.all(turn >= -1e-9)
    # the arc is tangent to both segments: the path leaves x = 8, meets x = 10 at y = 2
    on_arc = (out[:, 0] > 8.0 + 1e-9) & (out[:, 1] < 2.0 - 1e-9)
    centre = np.array([8.0, 2.0])
    np.testing.assert_allclose(np.hypot(*(out[on_arc, :2] - centre).T), 2.0, atol=1e-9)
    np.testing.assert_allclose(out[-1], [10.0, 10.0, np.pi / 2], atol=1e-9)  # stops at the end


def test_rounded_waypoints_need_room_for_their_arcs():
    with pytest.raises(ValidationError, match="turn_radius"):
        Waypoints(points=[(0, 0), (1, 0), (1, 1)], turn_radius=5.0)


def test_waypoint_errors_name_the_points_and_the_radius_that_fits(tmp_path):
    with pytest.raises(ValidationError, match=r"points 0 and 1 are both \[0, 0\]"):
        Waypoints(points=[(0, 0), (0, 0), (1, 1)])
    # an end segment has one corner, a middle one two; the largest radius that fits is given
    with pytest.raises(ValidationError, match=r"corner \(point 1\).*turn_radius <= 1 m"):
        Waypoints(points=[(0, 0), (1, 0), (1, 5)], turn_radius=5.0)
    with pytest.raises(ValidationError, match=r"corners \(points 1 and 2\).*turn_radius <= 0.5 m"):
        Waypoints(points=[(0, 0), (10, 0), (10, 1), (20, 1)], turn_radius=2.0)
    # in a file the error points at turn_radius's own line, not at the whole mapping
    path = tmp_path / "s.yaml"
    path.write_text(
        "robots: [{name: leader}]\nleader_reference:\n  type: waypoints\n"
        "  points: [[0, 0], [1, 0], [1, 5]]\n  turn_radius: 5\n"
    )
    result = invoke("validate", str(path))
    assert result.exit_code == 2
    assert "s.yaml:5:3: leader_reference.turn_radius:" in result.output
    assert "Traceback" not in result.output


def test_a_segment_too_short_for_its_arcs_is_said_in_a_sentence():
    with pytest.raises(ValidationError) as one:
        Waypoints(points=[(0, 0), (2, 0), (2, 2)], turn_radius=5.0)
    assert (
        "segment 0 (points 0 to 1) is 2 m long, shorter than the 5 m that the arc of "
        "turn_radius 5 m at its corner (point 1) needs; use turn_radius <= 2 m, or move the "
        "points apart"
    ) in str(one.value)
    with pytest.raises(ValidationError) as two:
        Waypoints(points=[(0, 0), (10, 0), (10, 1), (20, 1)], turn_radius=2.0)
    assert (
        "segment 1 (points 1 to 2) is 1 m long, shorter than the 4 m that the arcs of "
        "turn_radius 2 m at its corners (points 1 and 2) need; use turn_radius <= 0.5 m"
    ) in str(two.value)


def test_zero_turn_radius_is_the_sharp_path():
    pts = [(0, 0), (2, 0), (2, 3), (-1, 3)]
    t = np.linspace(0, 20, 401)
    np.testing.assert_array_equal(
        Waypoints(points=pts, turn_radius=0.0).poses(t), Waypoints(points=pts).poses(t)
    )


def test_a_reaimed_goal_starts_where_the_robot_is_and_holds_its_heading_near_the_point():
    from formcli.scenario.trajectory import REAIM_HOLD_M, Goal

    goal = Goal(point=(4.0, 0.0), speed=0.5, start=(0.0, 0.0), reaim=True)
    t = np.arange(5) * 0.5
    poses, held = goal.reaimed(np.array([1.0, 1.0]), None, t)
    np.testing.assert_allclose(poses[0], [1.0, 1.0, np.arctan2(-1.0, 3.0)])
    np.testing.assert_allclose(np.hypot(*np.diff(poses[:, :2], axis=0).T), 0.25)  # 0.5 m/s
    assert held == poses[0, 2]
    # near the point the line's direction is noise: the heading is held, the point reached
    near = np.array([4.0 - REAIM_HOLD_M / 2, 0.01])
    poses, again = goal.reaimed(near, held, t)
    assert again == held and np.all(poses[:, 2] == held)
    np.testing.assert_allclose(poses[-1, :2], [4.0, 0.0])
