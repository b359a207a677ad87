"""Tests of formcli.model.avoidance, the safety rows of the QPs, and of the obstacles'
geometry they use."""

from __future__ import annotations

import all_pairs
import numpy as np
import pytest

from formcli.model.avoidance import (
    SEPARATION_TURN_DEG,
    _keep_right,
    _turn_right,
    check_steps,
    limit_steps,
)
from formcli.scenario.obstacles import CircleObstacle, MovingCircle, Polygon, Wall

SHAPES = [
    CircleObstacle(type="circle", center=(1.0, 2.0), radius=0.5),
    MovingCircle(type="moving_circle", center=(0.0, 0.0), radius=0.3, velocity=(1.0, -0.5)),
    Polygon(type="polygon", points=[(0, 0), (2, 0), (2.5, 1), (1, 2)]),
    Wall(type="wall", points=[(0, 0), (3, 1)], thickness=0.2),
]


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.type)
def test_the_support_line_holds_every_point_of_the_shape(shape):
    """``highest(n)`` is max n . x over the shape: sampled points inside it never exceed it,
    and the nearest point of the boundary in that direction reaches it."""
    rng = np.random.default_rng(3)
    angles = rng.uniform(0, 2 * np.pi, 50)
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    times = np.full(50, 1.5)
    points = rng.uniform(-1.5, 4.0, (20000, 2))
    d, _ = shape.distance_and_normal(points, np.full(len(points), 1.5))
    inside = points[d <= 0]
    assert len(inside) > 100
    top = shape.highest(normals, times)
    reach = np.max(normals @ inside.T, axis=1)
    assert np.all(reach <= top + 1e-12)
    assert np.all(top - reach < 0.05)  # the samples come close to the support line


def test_head_on_normals_turn_right_and_stay_parallel_for_a_pair():
    east, west = np.array([[1.0, 0.0]]), np.array([[-1.0, 0.0]])
    # robot a heads east toward b, which heads west: normals a <- b is west, b <- a east
    ax, ay = _keep_right(np.array([-1.0]), np.array([0.0]), east)
    bx, by = _keep_right(np.array([1.0]), np.array([0.0]), west)
    assert ay[0] < 0 and by[0] > 0  # a is pushed to its right (south), b to its right (north)
    np.testing.assert_allclose([ax[0], ay[0]], [-bx[0], -by[0]])  # parallel planes
    np.testing.assert_allclose(np.hypot(ax, ay), 1.0)
    # a neighbour beside or behind: left alone
    sx, sy = _keep_right(np.array([0.0]), np.array([1.0]), east)
    np.testing.assert_allclose([sx[0], sy[0]], [0.0, 1.0])


def test_limit_rows_sit_at_the_ends_of_the_move_blocks():
    np.testing.assert_array_equal(
        limit_steps(np.array([0, 1, 3, 7, 15, 30]), 60), [0, 2, 6, 14, 29, 59]
    )
    steps = check_steps(40)
    assert steps[0] == 2 and steps[-1] == 40 and len(steps) <= 8
    assert np.all(np.diff(steps) > 0)
    assert list(check_steps(1)) == [1]


def test_the_neighbours_are_the_nearest_of_every_pair():
    """``_nearest`` (``proximity.nearest_robots``, tested there on harder positions) gives
    each robot's nearest robots as comparing every pair does, itself first."""
    from formcli.model import avoidance

    rng = np.random.default_rng(5)
    positions = rng.uniform(0, 10, (60, 2))
    indices = np.arange(0, 60, 7)
    pairs = avoidance._nearest(positions, indices, 7, 3.0)
    np.testing.assert_array_equal(pairs, all_pairs.nearest_robots(positions, indices, 7, 3.0))
    assert np.any(pairs == len(positions)) and np.all(pairs[:, 0] == indices)


def test_separation_normals_turn_clockwise_and_a_pairs_stay_opposite():
    rng = np.random.default_rng(3)
    angle = rng.uniform(-np.pi, np.pi, 16)
    nx, ny = _turn_right(np.cos(angle), np.sin(angle))
    turned = np.arctan2(ny, nx)
    np.testing.assert_allclose(np.hypot(nx, ny), 1.0)
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (angle - turned))), np.radians(SEPARATION_TURN_DEG)
    )
    # robot j's normal is minus robot i's: turned the same way, the planes stay parallel
    mx, my = _turn_right(-np.cos(angle), -np.sin(angle))
    np.testing.assert_allclose(mx, -nx, atol=1e-12)
    np.testing.assert_allclose(my, -ny, atol=1e-12)
