"""Tests of formcli.model.formation: the paper's formation slots, measure, leader prediction."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formcli.model.formation import (
    approach_references,
    desired_poses,
    measure,
    plan_references,
    predict_leader,
    travel_headings,
)
from formcli.records import wrap

L = 2.1
PSI1, PSI2 = np.deg2rad(16.7), np.deg2rad(163.3)
BACK = L * np.sin(PSI1)  # 0.6034 m
SIDE = L * np.cos(PSI1)  # 2.0115 m


def rot(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_paper_numbers():
    assert BACK == pytest.approx(0.6034, abs=1e-4)
    assert SIDE == pytest.approx(2.0115, abs=1e-4)


@pytest.mark.parametrize(
    ("convention", "angle", "offset"),
    [
        ("lateral", PSI1, (-BACK, SIDE)),  # behind, to the left
        ("lateral", PSI2, (-BACK, -SIDE)),  # behind, to the right
        ("heading", PSI1, (SIDE, BACK)),  # ahead, left
        ("heading", PSI2, (-SIDE, BACK)),  # behind, left
    ],
)
@pytest.mark.parametrize("leader_heading", [0.0, 0.7, np.pi / 2, -2.5, np.pi])
def test_desired_poses_paper_numbers(convention, angle, offset, leader_heading):
    leader = np.array([[3.0, -1.0, leader_heading], [0.0, 0.0, leader_heading]])
    out = desired_poses(leader, L, angle, convention)
    assert out.shape == (2, 3)
    expected_xy = leader[:, :2] + rot(leader_heading) @ np.array(offset)
    np.testing.assert_allclose(out[:, :2], expected_xy, atol=1e-12)
    np.testing.assert_allclose(out[:, 2], leader_heading, atol=0)  # leader's heading kept
    np.testing.assert_allclose(np.hypot(*(out[:, :2] - leader[:, :2]).T), L, rtol=1e-12)


def test_desired_poses_rounded_paper_values_at_heading_zero():
    leader = np.array([0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        desired_poses(leader, L, PSI1, "lateral")[0], [-0.60, 2.01, 0.0], atol=0.005
    )
    np.testing.assert_allclose(
        desired_poses(leader, L, PSI2, "lateral")[0], [-0.60, -2.01, 0.0], atol=0.005
    )
    np.testing.assert_allclose(
        desired_poses(leader, L, PSI1, "heading")[0], [2.01, 0.60, 0.0], atol=0.005
    )
    np.testing.assert_allclose(
        desired_poses(leader, L, PSI2, "heading")[0], [-2.01, 0.60, 0.0], atol=0.005
    )


def test_desired_poses_does_not_modify_leader():
    leader = np.array([[1.0, 2.0, 0.3]])
    desired_poses(leader, L, PSI1, "lateral")
    np.testing.assert_array_equal(leader, [[1.0, 2.0, 0.3]])


def test_lateral_wedge_is_symmetric():
    leader = np.array([[0.0, 0.0, 0.4]])
    a = desired_poses(leader, L, PSI1, "lateral")[0, :2]
    b = desired_poses(leader, L, PSI2, "lateral")[0, :2]
    # mirror images about the leader's heading axis
    ax = np.array([np.cos(0.4), np.sin(0.4)])
    assert a @ ax == pytest.approx(b @ ax)
    assert a @ ax == pytest.approx(-BACK)


angles = st.floats(-10.0, 10.0, allow_nan=False)
coords = st.floats(-100.0, 100.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    x=coords,
    y=coords,
    heading=angles,
    distance=st.floats(0.05, 20.0),
    angle=angles,
    convention=st.sampled_from(["lateral", "heading"]),
)
def test_measure_inverts_desired_poses(x, y, heading, distance, angle, convention):
    leader = np.array([x, y, heading])
    follower = desired_poses(leader, distance, angle, convention)[0]
    d, a = measure(leader, follower, convention)
    assert d == pytest.approx(distance, rel=1e-9, abs=1e-9)
    assert -np.pi < a <= np.pi
    assert abs(wrap(a - angle)) < 1e-8


@pytest.mark.parametrize("convention", ["lateral", "heading"])
def test_measure_paper_slots(convention):
    leader = np.array([1.0, 1.0, 0.2])
    for psi in (PSI1, PSI2):
        d, a = measure(leader, desired_poses(leader, L, psi, convention)[0], convention)
        assert d == pytest.approx(L)
        assert a == pytest.approx(psi)


def euler_unicycle(pose, speed, turn_rate, dt, steps):
    out = []
    x, y, psi = pose
    for _ in range(steps):
        x, y, psi = x + dt * speed * np.cos(psi), y + dt * speed * np.sin(psi), psi + dt * turn_rate
        out.append((x, y, psi))
    return np.array(out)


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.0, np.pi])
def test_predict_leader_straight_line(heading):
    dt, speed = 0.05, 1.3
    previous = np.array([2.0, -1.0, heading])
    direction = np.array([np.cos(heading), np.sin(heading)])
    current = np.array([*(previous[:2] + dt * speed * direction), heading])
    out = predict_leader(current, previous, dt, 10)
    assert out.shape == (10, 3)
    j = np.arange(1, 11)[:, None]
    np.testing.assert_allclose(out[:, :2], current[:2] + j * dt * speed * direction, atol=1e-12)
    np.testing.assert_allclose(out[:, 2], heading, atol=1e-12)


@pytest.mark.parametrize(("speed", "turn_rate"), [(1.0, 0.3), (0.5, -1.2), (2.0, 0.0125)])
def test_predict_leader_constant_twist_circle(speed, turn_rate):
    dt = 0.05
    start = np.array([0.5, 0.2, 0.4])
    path = euler_unicycle(start, speed, turn_rate, dt, 25)
    previous, current = path[3], path[4]
    out = predict_leader(current, previous, dt, 20)
    np.testing.assert_allclose(out, path[5:25], atol=1e-10)


def test_predict_leader_heading_across_pi():
    """Measured headings wrapped to (-pi, pi]: the turn rate is not off by 2 pi / dt."""
    dt, speed, turn_rate = 0.05, 1.0, 0.4
    start = np.array([0.0, 0.0, np.pi - 0.01])
    path = euler_unicycle(start, speed, turn_rate, dt, 6)
    previous = start
    current = path[0].copy()
    current[2] = wrap(current[2])  # now near -pi
    out = predict_leader(current, previous, dt, 5)
    np.testing.assert_allclose(out[:, :2], path[1:6, :2], atol=1e-10)
    np.testing.assert_allclose(wrap(out[:, 2] - path[1:6, 2]), 0.0, atol=1e-10)


def test_predict_leader_standing_still():
    pose = np.array([1.0, 2.0, 0.5])
    out = predict_leader(pose, pose, 0.05, 4)
    np.testing.assert_allclose(out, np.tile(pose, (4, 1)))


# ------------------------------------------------- references of the new controller


def _circle_slots(radius, speed, offset, steps, dt):
    """Slots at body offset ``offset`` (dx, dy) of a leader on a circle, (1, steps + 1, 3)."""
    t = dt * np.arange(steps + 1)
    theta = speed * t / radius
    heading = theta + np.pi / 2
    leader = np.column_stack([radius * np.cos(theta), radius * np.sin(theta), heading])
    dx, dy = offset
    out = leader.copy()
    out[:, 0] += dx * np.cos(heading) - dy * np.sin(heading)
    out[:, 1] += dx * np.sin(heading) + dy * np.cos(heading)
    return out[None]


def test_plan_references_are_the_slots_of_the_plan():
    rng = np.random.default_rng(3)
    now = rng.normal(size=(4, 3))
    plans = rng.normal(size=(4, 7, 3))
    distances = rng.uniform(0.5, 3.0, 4)
    angles = rng.uniform(-np.pi, np.pi, 4)
    for convention in ("lateral", "heading"):
        out = plan_references(now, plans, distances, angles, convention)
        assert out.shape == (4, 8, 3)
        for f in range(4):
            expected = desired_poses(
                np.vstack([now[f], plans[f]]), distances[f], angles[f], convention
            )
            np.testing.assert_allclose(out[f], expected, atol=1e-14)


def test_travel_headings_point_along_a_slot_behind_a_turning_leader():
    # 2 m behind a leader on a 10 m circle: the slot moves atan(0.2) = 11.3 deg off the
    # leader's heading, toward the centre
    dt, radius = 0.05, 10.0
    slots = _circle_slots(radius, 1.0, (-2.0, 0.0), 40, dt)
    out = travel_headings(slots, dt)
    offset = wrap(out[0, :, 2] - slots[0, :, 2])
    np.testing.assert_allclose(offset, -np.arctan(2.0 / radius), atol=3e-3)
    # a slot straight ahead of a leader on a line keeps the leader's heading exactly
    line = np.zeros((1, 5, 3))
    line[0, :, 0] = 0.05 * np.arange(5)
    np.testing.assert_array_equal(travel_headings(line, dt), line)


def test_travel_headings_keep_the_leader_heading_of_a_slot_not_moving_forward():
    slots = np.zeros((1, 4, 3))  # standing still
    np.testing.assert_array_equal(travel_headings(slots, 0.05), slots)
    backward = np.zeros((1, 4, 3))
    backward[0, :, 0] = -0.05 * np.arange(4)  # moving against its heading
    np.testing.assert_array_equal(travel_headings(backward, 0.05), backward)


def test_approach_is_the_slot_near_it_and_decays_from_far():
    dt, N = 0.05, 60
    slots = np.zeros((2, N + 1, 3))
    slots[:, :, 0] = dt * np.arange(N + 1)  # 1 m/s along x, heading 0
    poses = np.array([[0.1, 0.15, 0.0], [0.0, 1.2, 0.0]])  # within 0.2 m; 1 m beyond it
    out = approach_references(slots, poses, dt, 1.0, 0.2, np.deg2rad(30))
    np.testing.assert_array_equal(out[0], slots[0])
    # 1.0 m of cross-track error beyond the 0.2 m; the angle cap asks for T >= 1/tan(30 deg)
    tau = 1.0 / np.tan(np.deg2rad(30))
    t = dt * np.arange(N + 1)
    np.testing.assert_allclose(out[1, :, 1], np.exp(-t / tau), atol=1e-12)
    np.testing.assert_allclose(out[1, :, 0], slots[1, :, 0], atol=1e-12)
    # heading toward the slot (down), never steeper than the cap
    assert np.all(out[1, :, 2] < 0)
    assert np.max(np.abs(out[1, :, 2])) <= np.deg2rad(30) + 1e-12


@pytest.mark.parametrize("ahead", [0.5, 1.0, 2.0, 5.0])
@pytest.mark.parametrize("fraction", [0.0, 0.5, 0.9])
def test_approach_never_asks_a_follower_ahead_to_go_slower_than_the_fraction(ahead, fraction):
    dt, N, speed = 0.05, 60, 1.0
    slots = np.zeros((1, N + 1, 3))
    slots[0, :, 0] = speed * dt * np.arange(N + 1)
    poses = np.array([[ahead, 0.0, 0.0]])  # ahead of its slot, on its line
    out = approach_references(slots, poses, dt, 1.0, 0.05, np.deg2rad(30), fraction)
    along_speed = np.diff(out[0, :, 0]) / dt
    # each step averages the decay's rate, steepest at t = 0: v - a'/T >= f v bounds them all
    assert np.min(along_speed) >= fraction * speed - 1e-12
    assert out[0, 0, 0] == pytest.approx(ahead - 0.05)


@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-np.pi, np.pi))
@settings(max_examples=40, deadline=None)
def test_approach_never_asks_for_more_than_the_offset(dx, dy, heading):
    dt, N = 0.05, 20
    slots = np.zeros((1, N + 1, 3))
    slots[0, :, 0] = dt * np.arange(N + 1) * np.cos(heading)
    slots[0, :, 1] = dt * np.arange(N + 1) * np.sin(heading)
    slots[0, :, 2] = heading
    out = approach_references(slots, np.array([[dx, dy, heading]]), dt, 1.0, 0.2, 0.5)
    gap = np.hypot(*(out[0, :, :2] - slots[0, :, :2]).T)
    assert np.all(np.diff(gap) <= 1e-12)  # the approach only closes in
    assert gap[0] <= np.hypot(dx, dy) + 1e-12


# ------------------------------------------------------------------ trail following (issue 21)


def test_a_trail_slot_on_a_straight_path_is_the_rigid_slot():
    from formcli.model.formation import PathHistory, trail_offsets, trail_references

    leader = np.array([2.0, 1.0, 0.3])
    history = PathHistory(leader, keep_m=5.0)
    ahead = np.array([leader + [0.1 * j * np.cos(0.3), 0.1 * j * np.sin(0.3), 0] for j in range(4)])
    for convention, angle in (("lateral", 2.0), ("heading", 2.8)):
        along, across = trail_offsets(np.array([1.5]), np.array([angle]), convention)
        trail = trail_references(history.poses, ahead, along[0], across[0])
        rigid = desired_poses(ahead, 1.5, angle, convention)
        np.testing.assert_allclose(trail, rigid, atol=1e-12)


def test_a_trail_slot_lies_on_the_path_behind_a_corner():
    """The leader went east to (5, 0), then north to (5, 2): 3 m behind it along the path
    is (4, 0), heading east, where a rigid slot would be (5, -1), off the path."""
    from formcli.model.formation import trail_references

    history = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [5.0, 1.0, np.pi / 2]])
    ahead = np.array([[5.0, 2.0, np.pi / 2], [5.0, 3.0, np.pi / 2]])
    out = trail_references(history, ahead, along=-3.0, across=0.0)
    np.testing.assert_allclose(out[0], [4.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[1], [5.0, 0.0, 0.0], atol=1e-12)  # a row ahead: 1 m on
    left = trail_references(history, ahead, along=-3.0, across=0.5)
    np.testing.assert_allclose(left[0], [4.0, 0.5, 0.0], atol=1e-12)


def test_a_trail_slot_past_the_history_lies_on_the_predicted_path():
    from formcli.model.formation import trail_references

    history = np.array([[0.0, 0.0, 0.0]])
    ahead = np.array([[0.5, 0.0, 0.0], [2.5, 0.0, 0.0], [2.5, 3.0, np.pi / 2]])
    out = trail_references(history, ahead, along=-1.0, across=0.0)
    np.testing.assert_allclose(out[:, :2], [[-0.5, 0.0], [1.5, 0.0], [2.5, 2.0]], atol=1e-12)


def test_the_path_history_stays_bounded():
    from formcli.model.formation import PathHistory

    history = PathHistory(np.array([0.0, 0.0, 0.0]), keep_m=2.0)
    for k in range(5000):  # 250 m along a circle of 10 m, 5 cm apart
        angle = 0.005 * k
        history.add(np.array([10 * np.sin(angle), 10 - 10 * np.cos(angle), angle]))
    steps = np.hypot(*np.diff(history.poses[:, :2], axis=0).T)
    assert 2.0 <= steps.sum() < 2.0 + 0.06
    assert len(history.poses) <= 2.0 / 0.05 + 3
    for _ in range(100):  # standing still adds nothing
        history.add(history.poses[-1].copy())
    assert len(history.poses) <= 2.0 / 0.05 + 3
