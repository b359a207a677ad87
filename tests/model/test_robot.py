"""Tests of formcli.model.robot: the equations of docs/DESIGN.md §1, the Euler step and its
Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from formcli.model.robot import C, RobotParams, derivative, step, step_jacobians

PAPER = RobotParams()  # m = 2, r = 0.05, b = 0.05, I_z = 1: 1/(m r) = 10, b/(r I_z) = 1
OTHER = RobotParams(mass=4.0, wheel_radius=0.1, half_axle=0.2, inertia=0.5)  # 2.5 and 4


def test_paper_defaults():
    assert (PAPER.mass, PAPER.wheel_radius, PAPER.half_axle, PAPER.inertia) == (
        2.0,
        0.05,
        0.05,
        1.0,
    )


@pytest.mark.parametrize(
    ("params", "s", "tau", "expected"),
    [
        # heading along +y: all speed goes into y'
        (PAPER, [1.0, 2.0, np.pi / 2, 3.0, 0.5], [0.2, 0.1], [0.0, 3.0, 0.5, 3.0, 0.1]),
        # psi = 60 deg, u = 2: x' = 1, y' = sqrt(3); equal torques do not turn
        (PAPER, [0.0, 0.0, np.pi / 3, 2.0, -0.3], [0.05, 0.05], [1.0, np.sqrt(3), -0.3, 1.0, 0]),
        # opposite torques do not accelerate; heading pi: moving along -x
        (PAPER, [5.0, -1.0, np.pi, 1.5, 0.0], [0.1, -0.1], [-1.5, 0.0, 0.0, 0.0, 0.2]),
        # other constants: u' = 2.5 (tau_r + tau_l), omega' = 4 (tau_r - tau_l)
        (OTHER, [0.0, 0.0, 0.0, 1.0, 2.0], [0.3, 0.1], [1.0, 0.0, 2.0, 1.0, 0.8]),
        (OTHER, [0.0, 0.0, -np.pi / 2, 0.5, 0.0], [-0.2, 0.0], [0.0, -0.5, 0.0, -0.5, -0.8]),
    ],
)
def test_derivative_hand_computed(params, s, tau, expected):
    ds = derivative(params, np.array(s, float), np.array(tau, float))
    assert ds.shape == (5,)
    np.testing.assert_allclose(ds, expected, atol=1e-12)


def test_step_is_forward_euler_hand_computed():
    s = np.array([1.0, 2.0, np.pi / 2, 3.0, 0.5])
    tau = np.array([0.2, 0.1])
    nxt = step(PAPER, s, tau, 0.05)
    # s + 0.05 * [0, 3, 0.5, 3, 0.1]
    np.testing.assert_allclose(nxt, [1.0, 2.15, np.pi / 2 + 0.025, 3.15, 0.505], atol=1e-12)
    # the input is not modified
    np.testing.assert_array_equal(s, [1.0, 2.0, np.pi / 2, 3.0, 0.5])


def test_step_zero_dt_and_rest():
    s = np.array([0.3, -0.2, 1.0, 0.0, 0.0])
    np.testing.assert_array_equal(step(PAPER, s, np.array([0.4, -0.7]), 0.0), s)
    np.testing.assert_array_equal(step(PAPER, s, np.zeros(2), 0.05), s)


def test_output_matrix_selects_pose():
    s = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(C @ s, [1.0, 2.0, 3.0])


def _fd_jacobians(params, s, tau, dt, eps=1e-6):
    A = np.empty((5, 5))
    B = np.empty((5, 2))
    for i in range(5):
        d = np.zeros(5)
        d[i] = eps
        A[:, i] = (step(params, s + d, tau, dt) - step(params, s - d, tau, dt)) / (2 * eps)
    for i in range(2):
        d = np.zeros(2)
        d[i] = eps
        B[:, i] = (step(params, s, tau + d, dt) - step(params, s, tau - d, dt)) / (2 * eps)
    return A, B


@pytest.mark.parametrize("params", [PAPER, OTHER])
@pytest.mark.parametrize("seed", range(8))
def test_step_jacobians_match_finite_differences(params, seed):
    rng = np.random.default_rng(seed)
    s = np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(-4, 4, 1), rng.uniform(-2, 2, 2)])
    tau = rng.uniform(-0.5, 0.5, 2)
    dt = float(rng.choice([0.05, 0.1, 0.01]))
    A, B = step_jacobians(params, s, dt)
    A_fd, B_fd = _fd_jacobians(params, s, tau, dt)
    assert A.shape == (5, 5) and B.shape == (5, 2)
    np.testing.assert_allclose(A, A_fd, atol=1e-7)
    np.testing.assert_allclose(B, B_fd, atol=1e-7)
    # B is independent of the state and equals dt * d s'/d tau
    np.testing.assert_allclose(B, dt * params.input_matrix(), atol=0)


def test_torques_do_not_move_the_pose_within_one_step():
    """C B = 0: why the paper's literal prediction matrix C~ G is zero (docs/DESIGN.md §2)."""
    rng = np.random.default_rng(42)
    for _ in range(5):
        s = rng.normal(size=5)
        _, B = step_jacobians(PAPER, s, 0.05)
        np.testing.assert_array_equal(B[:3], 0.0)
        np.testing.assert_array_equal(C @ B, 0.0)
        assert np.all(B[3] > 0)
        assert B[4, 0] > 0 > B[4, 1]
    # but two steps do move the pose: C A B != 0 when the speed changes the position
    A, B = step_jacobians(PAPER, np.array([0, 0, 0.3, 1.0, 0]), 0.05)
    assert np.abs(C @ A @ B).max() > 0


def test_input_matrix_paper_values():
    B = PAPER.input_matrix()
    expected = np.zeros((5, 2))
    expected[3] = [10.0, 10.0]
    expected[4] = [1.0, -1.0]
    np.testing.assert_allclose(B, expected, rtol=1e-12)
