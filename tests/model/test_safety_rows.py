"""Tests of formcli.model.safety_rows, the compiled speed, turn-rate and separation rows,
against the rules of ``avoidance``'s docstring written out here in numpy."""

from __future__ import annotations

import numpy as np
import pytest

from formcli.model.avoidance import SEPARATION_TURN_DEG, _turn_right
from formcli.model.safety_rows import limit_and_separation_rows, neighbour_inputs

ANGLE = np.radians(SEPARATION_TURN_DEG)


def _reference(Phi, y0, Phi_rates, rates0, limits, checks, speed, turn, others, need, split, share):
    """The rows as numpy builds them over the whole fleet: speed lower, speed upper, turn
    lower, turn upper (each at ``limits``), then K x P separation rows; slack coefficients
    (r, q) of each row's own group, kept where the nominal plan breaks the row."""
    count, _, n = Phi.shape
    A, lo, hi, sign = [], [], [], []
    for offset, bounds in ((0, speed), (1, np.column_stack([-turn, turn]))):
        at = 2 * limits + offset
        value = rates0[:, at]
        for s, lower, upper in (
            (1.0, bounds[:, :1] - value, np.full(value.shape, np.inf)),
            (-1.0, np.full(value.shape, -np.inf), bounds[:, 1:] - value),
        ):
            A.append(Phi_rates[:, at])
            lo.append(lower)
            hi.append(upper)
            sign.append(np.full(value.shape, s))
    K, P = need.shape[1], len(checks)
    own = np.stack([y0[:, 3 * checks], y0[:, 3 * checks + 1]], axis=-1)  # (r, P, 2)
    gap = own[:, None] - others.reshape(count, K, P, 2)
    length = np.hypot(gap[..., 0], gap[..., 1])
    safe = length > 1e-9
    nx = np.where(safe, gap[..., 0] / np.where(safe, length, 1.0), 1.0)
    ny = np.where(safe, gap[..., 1] / np.where(safe, length, 1.0), 0.0)
    nx, ny = _turn_right(nx, ny)
    px, py = Phi[:, 3 * checks], Phi[:, 3 * checks + 1]
    rows = nx[..., None] * px[:, None] + ny[..., None] * py[:, None]
    along = nx * gap[..., 0] + ny * gap[..., 1]
    active = np.isfinite(need)[:, :, None] & np.ones((1, 1, P), dtype=bool)
    bound = np.where(
        split[:, :, None], share[:, None, None] - along / 2, np.nan_to_num(need)[:, :, None] - along
    )
    A.append(np.where(active[..., None], rows, 0.0).reshape(count, K * P, n))
    lo.append(np.where(active, bound, -np.inf).reshape(count, K * P))
    hi.append(np.full((count, K * P), np.inf))
    sign.append(np.where(active, 1.0, 0.0).reshape(count, K * P))
    A, lo, hi, sign = (np.concatenate(x, axis=1) for x in (A, lo, hi, sign))
    broken = (lo > 0) | (hi < 0)
    return A, sign * broken, lo, hi


def _inputs(seed: int, count: int = 40, K: int = 3, P: int = 4, n: int = 6, N: int = 12):
    rng = np.random.default_rng(seed)
    Phi = rng.normal(size=(count, 3 * N, n))
    y0 = rng.normal(size=(count, 3 * N))
    Phi_rates = rng.normal(size=(count, 2 * N, n))
    rates0 = rng.normal(scale=0.8, size=(count, 2 * N))
    limits = np.array([0, 2, N - 1])
    checks = np.array([0, 3, 7, N - 1])[:P]
    speed = np.column_stack([rng.uniform(-0.6, 0.0, count), rng.uniform(0.2, 1.0, count)])
    turn = rng.uniform(0.2, 1.5, count)
    others = np.stack([y0[:, 3 * checks], y0[:, 3 * checks + 1]], axis=-1)[:, None] + rng.normal(
        scale=0.3, size=(count, K, P, 2)
    )
    others[0, 0, 1] = [y0[0, 3 * checks[1]], y0[0, 3 * checks[1] + 1]]  # a zero gap
    need = rng.uniform(0.1, 0.5, (count, K))
    need[rng.uniform(size=(count, K)) < 0.3] = np.nan  # empty slots
    split = rng.uniform(size=(count, K)) < 0.5
    share = rng.uniform(0.05, 0.2, count)
    return (
        Phi,
        y0,
        Phi_rates,
        rates0,
        limits,
        checks,
        speed,
        turn,
        others.reshape(count, K * P, 2),
        need,
        split,
        share,
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_kernel_builds_the_rows_numpy_builds(seed):
    """Every row's coefficients and bounds as the element-wise numpy of the rules (within
    rounding: other code), which entries are zero, infinite or slack the same exactly."""
    args = _inputs(seed)
    columns = np.array([0, 1, 2])
    A, S, lo, hi, used, checked = limit_and_separation_rows(
        *args, np.cos(ANGLE), np.sin(ANGLE), columns, 4
    )
    A_ref, sign_ref, lo_ref, hi_ref = _reference(*args)
    np.testing.assert_array_equal(used, np.any(S != 0, axis=1))  # the slacks each QP needs
    assert checked.all()  # every row finite, no NaN bound
    np.testing.assert_allclose(A, A_ref, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(A == 0, A_ref == 0)
    np.testing.assert_array_equal(np.isinf(lo), np.isinf(lo_ref))
    np.testing.assert_array_equal(np.isinf(hi), np.isinf(hi_ref))
    finite = np.isfinite(lo_ref)
    np.testing.assert_allclose(lo[finite], lo_ref[finite], rtol=1e-13, atol=1e-13)
    finite = np.isfinite(hi_ref)
    np.testing.assert_allclose(hi[finite], hi_ref[finite], rtol=1e-13, atol=1e-13)
    # each row's slack in its group's column only: speed 0, turn 1, robots 2, none in 3
    Nu = len(args[4])
    group = np.repeat([0, 1, 2], [2 * Nu, 2 * Nu, S.shape[1] - 4 * Nu])
    np.testing.assert_array_equal(S[:, np.arange(S.shape[1]), group], sign_ref)
    S[:, np.arange(S.shape[1]), group] = 0.0
    assert not S.any()
    assert sign_ref.any() and (sign_ref == 0).any()  # broken and kept-hard rows both occur


def test_a_gap_whose_squares_overflow_has_the_rows_of_its_direction():
    """A neighbour 1e200 m away (its squares overflow a double) and one 1e-7 m away: the
    rows of the direction to them, as numpy's ``hypot`` gives it."""
    args = _inputs(3)
    Phi, y0, *_, checks, _, _, others, need, split, share = args
    need[:] = 0.3
    split[:] = False
    at = 3 * checks[0]
    others[1, 0] = y0[1, at] - 1e200, y0[1, at + 1] + 3e199
    others[2, 0] = y0[2, at] + 1e-7, y0[2, at + 1]
    A, S, lo, hi, _, checked = limit_and_separation_rows(
        *args, np.cos(ANGLE), np.sin(ANGLE), np.array([0, 1, 2]), 4
    )
    A_ref, _, lo_ref, _ = _reference(*args)
    assert checked[1] and checked[2]
    np.testing.assert_allclose(A[1:3], A_ref[1:3], rtol=1e-13, atol=1e-13)
    row = 4 * len(args[4])  # the first separation row: neighbour 0 at the first check
    assert A[1, row].any() and lo[1, row] < -1e199
    np.testing.assert_allclose(lo[2, row], lo_ref[2, row], rtol=1e-13)


@pytest.mark.parametrize(
    "spoil",
    [
        "inf Phi_rates",  # a limit row's coefficient
        "nan rates0",  # a limit row's bound
        "nan speed limit",
        "inf Phi",  # a separation row's coefficient
        "nan y0",  # a separation row's normal and bound
        "inf neighbour",
        "nan share",  # a split row's bound
    ],
)
def test_the_kernel_flags_each_robot_whose_rows_fail_the_qps_checks(spoil):
    """``finite``: False for the robot whose rows have a non-finite coefficient or a NaN
    bound (``QP``'s checks, which ``predict_many`` then skips), True for every other; the
    inputs are spoilt where the rows read them (the first limit step, the first check step,
    a neighbour that is present)."""
    args = list(_inputs(5))
    Phi, y0, Phi_rates, rates0, limits, checks, speed, turn, others, need, split, share = args
    need[:] = 0.3  # every neighbour present
    split[:] = spoil == "nan share"
    robot, at, check = 2, 2 * limits[0], 3 * checks[0]
    if spoil == "inf Phi_rates":
        Phi_rates[robot, at, 1] = np.inf
    elif spoil == "nan rates0":
        rates0[robot, at] = np.nan
    elif spoil == "nan speed limit":
        speed[robot, 0] = np.nan
    elif spoil == "inf Phi":
        Phi[robot, check, 0] = -np.inf
    elif spoil == "nan y0":
        y0[robot, check + 1] = np.nan
    elif spoil == "inf neighbour":
        others[robot, 0, 0] = np.inf
    else:
        share[robot] = np.nan
    *_, checked = limit_and_separation_rows(
        *args, np.cos(ANGLE), np.sin(ANGLE), np.array([0, 1, 2]), 3
    )
    expected = np.ones(len(Phi), dtype=bool)
    expected[robot] = False
    np.testing.assert_array_equal(checked, expected)


def test_rows_of_robots_without_neighbours_and_their_columns():
    """K = 0: the limit rows alone; a group with no slack column (-1) is never written."""
    Phi, y0, Phi_rates, rates0, limits, checks, speed, turn, _, _, _, share = _inputs(4)
    count = len(Phi)
    empty = np.zeros((count, 0, 2)), np.zeros((count, 0)), np.zeros((count, 0), dtype=bool)
    A, S, lo, hi, used, _ = limit_and_separation_rows(
        Phi, y0, Phi_rates, rates0, limits, checks, speed, turn, *empty, share,
        np.cos(ANGLE), np.sin(ANGLE), np.array([1, 0, -1]), 2,
    )  # fmt: skip
    np.testing.assert_array_equal(used, np.any(S != 0, axis=1))
    assert A.shape == (count, 4 * len(limits), Phi.shape[2]) and S.shape[2] == 2
    np.testing.assert_array_equal(A[:, : len(limits)], Phi_rates[:, 2 * limits])
    Nu = len(limits)
    assert not S[:, : 2 * Nu, 0].any() and not S[:, 2 * Nu :, 1].any()  # swapped columns


def _reference_neighbours(near, indices, total, K, predicted, checks, radii, margin, final):
    """The separation rows' inputs as numpy picks them over the fleet: each row's kept entries
    (robots, not the robot itself) to its front with one stable sort, the first K."""
    count, P = len(indices), len(checks)
    others = np.zeros((count, K, P, 2))
    need = np.full((count, K), np.nan)
    split = np.ones((count, K), dtype=bool)
    kept = (near < total) & (near != indices[:, None])
    front = np.argsort(~kept, axis=1, kind="stable")[:, :K]
    js = np.take_along_axis(near, front, axis=1)
    has = np.take_along_axis(kept, front, axis=1)
    rows, slots = np.nonzero(has)
    j = js[rows, slots]
    others[rows, slots] = predicted[j[:, None], checks]
    need[rows, slots] = radii[indices[rows]] + radii[j] + margin
    if final.size:
        split[rows, slots] = ~final[j]
    return others.reshape(count, K * P, 2), need, split


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("with_final", [False, True])
def test_the_neighbours_are_the_first_robots_of_each_row_but_itself(seed, with_final):
    """Rows with empty entries (``total``), the robot itself anywhere, fewer robots than K:
    the same neighbours, positions, distances and sides as numpy's pick."""
    rng = np.random.default_rng(seed)
    total, K, N = 30, 4, 10
    indices = rng.choice(total, 12, replace=False).astype(np.int64)
    near = rng.integers(0, total + 1, (12, K + 1)).astype(np.int64)  # total: no robot
    near[:, rng.integers(0, K + 1)] = indices  # the robot itself, somewhere in its row
    near[0] = [indices[0], total, total, total, total]  # nobody near
    predicted = rng.normal(size=(total, N, 2))
    checks = np.array([0, 2, 5, 9])
    radii = rng.uniform(0.1, 0.3, total)
    final = rng.uniform(size=total) < 0.5 if with_final else np.zeros(0, dtype=bool)
    args = (near, indices, total, K, predicted, checks, radii, 0.05, final)
    others, need, split = neighbour_inputs(*args)
    others_ref, need_ref, split_ref = _reference_neighbours(*args)
    np.testing.assert_array_equal(others, others_ref)  # copies of the predicted positions
    np.testing.assert_allclose(need, need_ref, rtol=1e-15)  # NaN where numpy has NaN
    np.testing.assert_array_equal(split, split_ref)
    assert np.isnan(need[0]).all() and np.isfinite(need).any()
