"""Tests of formcli.model.mpc: the prediction, the QP against an independent CVXPY model, the row
grouping of E and the heading unwrap of the reference."""

from __future__ import annotations

import dataclasses

import cvxpy as cp
import numpy as np
import pytest
from formcli.solvers import get_solver

from formcli.model.mpc import MPCController, MPCSettings, nominal_increments, predict, spread_starts
from formcli.model.robot import RobotParams, step, step_jacobians
from formcli.model.rollout import plan_poses, shifted_plans

PARAMS = RobotParams()
DT = 0.05
INF = np.inf


def make_settings(N=4, Nu=2, *, tau=(-INF, INF), dtau=(-INF, INF), y=None, linearise="shifted"):
    y_min, y_max = (np.full(3, -INF), np.full(3, INF)) if y is None else y
    return MPCSettings(
        horizon=N,
        control_horizon=Nu,
        Q=np.array([100.0, 500.0, 0.1]),
        R=np.array([0.1, 0.1]),
        tau_min=np.broadcast_to(np.asarray(tau[0], float), (2,)).copy(),
        tau_max=np.broadcast_to(np.asarray(tau[1], float), (2,)).copy(),
        dtau_min=np.broadcast_to(np.asarray(dtau[0], float), (2,)).copy(),
        dtau_max=np.broadcast_to(np.asarray(dtau[1], float), (2,)).copy(),
        y_min=np.asarray(y_min, float),
        y_max=np.asarray(y_max, float),
        linearise=linearise,
    )


def rollout(state, u_prev, increments, N, Nu):
    """Nonlinear plant: inputs u_prev + cumsum(increments), held after Nu. Poses (N*3,)."""
    inputs = u_prev + np.cumsum(increments.reshape(Nu, 2), axis=0)
    s = np.asarray(state, float)
    ys = []
    for t in range(N):
        s = step(PARAMS, s, inputs[min(t, Nu - 1)], DT)
        ys.append(s[:3])
    return np.concatenate(ys)


def fd_phi(state, u_prev, du0, N, Nu, eps=1e-6):
    n = Nu * 2
    J = np.empty((3 * N, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        J[:, i] = (
            rollout(state, u_prev, du0 + d, N, Nu) - rollout(state, u_prev, du0 - d, N, Nu)
        ) / (2 * eps)
    return J


def random_case(rng, Nu):
    state = np.array(
        [
            *rng.uniform(-3, 3, 2),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-1.5, 1.5),
            rng.uniform(-1, 1),
        ]
    )
    u_prev = rng.uniform(-0.3, 0.3, 2)
    du0 = rng.uniform(-0.1, 0.1, 2 * Nu)
    return state, u_prev, du0


# --------------------------------------------------------------------------- (1) prediction


@pytest.mark.parametrize("linearise", ["shifted", "hold"])
@pytest.mark.parametrize(("N", "Nu"), [(4, 2), (6, 1), (5, 5), (8, 3)])
@pytest.mark.parametrize("seed", range(3))
def test_prediction_matches_nonlinear_rollout(linearise, N, Nu, seed):
    rng = np.random.default_rng(1000 * seed + 10 * N + Nu)
    state, u_prev, du0 = random_case(rng, Nu)
    if linearise == "hold":
        du0 = np.zeros(2 * Nu)
    settings = make_settings(N, Nu, linearise=linearise)
    reference = rng.normal(size=(N, 3))
    pred = predict(PARAMS, settings, DT, state, u_prev, du0, reference)
    assert pred.Phi.shape == (3 * N, 2 * Nu)
    assert pred.y0.shape == (3 * N,)
    np.testing.assert_array_equal(pred.du0, du0)
    np.testing.assert_allclose(pred.y0, rollout(state, u_prev, du0, N, Nu), atol=1e-12)
    np.testing.assert_allclose(pred.Phi, fd_phi(state, u_prev, du0, N, Nu), atol=1e-7)
    # first output row is y(k+1): torques do not reach the pose within one step
    np.testing.assert_array_equal(pred.Phi[:3], 0.0)


def test_controller_nominal_increments_and_apply():
    settings = make_settings(4, 3)
    ctl = MPCController(PARAMS, settings, DT, u_initial=np.array([0.1, 0.2]))
    np.testing.assert_array_equal(ctl.nominal_increments(), np.zeros(6))
    pred = ctl.prepare(np.array([0, 0, 0, 1.0, 0]), np.zeros((4, 3)))

    class R:
        x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])

    tau = ctl.apply(pred, R())
    np.testing.assert_allclose(tau, [1.1, 2.2])
    np.testing.assert_array_equal(ctl.nominal_increments(), [3, 4, 5, 6, 0, 0])
    hold = MPCController(PARAMS, make_settings(4, 3, linearise="hold"), DT)
    hold.plan = np.arange(6.0)
    np.testing.assert_array_equal(hold.nominal_increments(), np.zeros(6))


# ---------------------------------------------------------------- (2) the QP against CVXPY


def independent_phi(state, u_prev, du0, N, Nu):
    """Chained Jacobians written out term by term: block (j, i) = sum over input steps t at
    which increment i is applied of C A_j ... A_{t+1} B_t (A_t, B_t at the nominal s_t)."""
    inputs = u_prev + np.cumsum(du0.reshape(Nu, 2), axis=0)
    s = np.asarray(state, float)
    As, Bs = [], []
    for t in range(N):
        A, B = step_jacobians(PARAMS, s, DT)
        As.append(A)
        Bs.append(B)
        s = step(PARAMS, s, inputs[min(t, Nu - 1)], DT)
    Phi = np.zeros((3 * N, 2 * Nu))
    for j in range(N):  # output y(k+j+1) = C s_{j+1}
        for i in range(Nu):
            block = np.zeros((5, 2))
            for t in range(i, j + 1):  # increment i acts on inputs t >= i
                M = Bs[t]
                for q in range(t + 1, j + 1):
                    M = As[q] @ M
                block += M
            Phi[3 * j : 3 * j + 3, 2 * i : 2 * i + 2] = block[:3]
    return Phi


def cvxpy_optimum(settings, state, u_prev, du0, reference):
    N, Nu = settings.horizon, settings.control_horizon
    y0 = rollout(state, u_prev, du0, N, Nu)
    Phi = independent_phi(state, u_prev, du0, N, Nu)
    v = cp.Variable(2 * Nu)
    y = y0 + Phi @ v
    Q = np.diag(settings.Q)
    R = np.diag(settings.R)
    cost = 0
    for j in range(N):
        cost += cp.quad_form(reference[j] - y[3 * j : 3 * j + 3], Q)
    cons = []
    u = u_prev
    for i in range(Nu):
        du_i = du0[2 * i : 2 * i + 2] + v[2 * i : 2 * i + 2]
        cost += cp.quad_form(du_i, R)
        u = u + du_i
        for k in range(2):
            if np.isfinite(settings.tau_min[k]):
                cons.append(u[k] >= settings.tau_min[k])
            if np.isfinite(settings.tau_max[k]):
                cons.append(u[k] <= settings.tau_max[k])
            if np.isfinite(settings.dtau_min[k]):
                cons.append(du_i[k] >= settings.dtau_min[k])
            if np.isfinite(settings.dtau_max[k]):
                cons.append(du_i[k] <= settings.dtau_max[k])
    for j in range(N):
        for k in range(3):
            if np.isfinite(settings.y_min[k]):
                cons.append(y[3 * j + k] >= settings.y_min[k])
            if np.isfinite(settings.y_max[k]):
                cons.append(y[3 * j + k] <= settings.y_max[k])
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert prob.status == cp.OPTIMAL
    # cost at v = 0: the constant the formcli QP leaves out
    const = sum(
        (reference[j] - y0[3 * j : 3 * j + 3]) @ Q @ (reference[j] - y0[3 * j : 3 * j + 3])
        for j in range(N)
    ) + sum(du0[2 * i : 2 * i + 2] @ R @ du0[2 * i : 2 * i + 2] for i in range(Nu))
    return v.value, prob.value, const, y0, Phi


QP_CASES = {
    # at speed 1 m/s, asked to go faster and to the left: torque and increment limits bind
    "torque_and_increment": dict(
        state=np.array([0.0, 0.0, 0.0, 1.0, 0.0]),
        u_prev=np.array([0.05, 0.05]),
        du0=np.array([0.01, -0.01, 0.0, 0.02]),
        reference=np.column_stack(
            [0.05 * 1.6 * np.arange(1, 5), 0.03 * np.arange(1, 5), np.full(4, 0.3)]
        ),
        limits=dict(tau=(-0.1, 0.12), dtau=(-0.06, 0.06)),
    ),
    # a pose limit on y below where the reference goes
    "pose_limit": dict(
        state=np.array([0.0, 0.0, 0.1, 1.0, 0.2]),
        u_prev=np.array([0.0, 0.0]),
        du0=np.zeros(4),
        reference=np.column_stack(
            [0.05 * np.arange(1, 5), 0.01 + 0.02 * np.arange(1, 5), np.full(4, 0.2)]
        ),
        limits=dict(
            tau=(-0.4, 0.4),
            y=(np.array([-INF, -INF, -INF]), np.array([INF, 0.0185, INF])),
        ),
    ),
}


@pytest.mark.parametrize("name", sorted(QP_CASES))
def test_qp_optimum_matches_independent_cvxpy(name):
    case = QP_CASES[name]
    settings = make_settings(4, 2, **case["limits"])
    pred = predict(
        PARAMS, settings, DT, case["state"], case["u_prev"], case["du0"], case["reference"]
    )
    x_ref, value_ref, const, y0, Phi = cvxpy_optimum(
        settings, case["state"], case["u_prev"], case["du0"], case["reference"]
    )
    np.testing.assert_allclose(pred.y0, y0, atol=1e-12)
    np.testing.assert_allclose(pred.Phi, Phi, atol=1e-12)
    result = get_solver("osqp", eps_abs=1e-10, eps_rel=1e-10).solve(pred.qp)
    assert result.converged, result.status
    np.testing.assert_allclose(result.x, x_ref, rtol=1e-5, atol=1e-9)
    # objectives agree up to the constant term (the cost at v = 0)
    assert pred.qp.objective(result.x) + const == pytest.approx(value_ref, rel=1e-7, abs=1e-9)
    assert pred.qp.objective(x_ref) + const == pytest.approx(value_ref, rel=1e-7, abs=1e-9)
    # the case is meant to exercise limits: some rows active, and the optimum differs from
    # the unconstrained one
    Ex = pred.qp.E @ result.x
    active = np.isclose(Ex, pred.qp.l, atol=1e-7) | np.isclose(Ex, pred.qp.h, atol=1e-7)
    assert active.any()
    x_free = np.linalg.solve(pred.qp.W, -pred.qp.c)
    assert np.abs(x_free - result.x).max() > 1e-3


def test_qp_cost_equals_cost_9_everywhere():
    """1/2 v'Wv + c'v + const equals cost (9) of the linear prediction at arbitrary v."""
    rng = np.random.default_rng(7)
    N, Nu = 5, 3
    settings = make_settings(N, Nu)
    state, u_prev, du0 = random_case(rng, Nu)
    reference = rollout(state, u_prev, du0, N, Nu).reshape(N, 3) + rng.normal(0, 0.1, (N, 3))
    pred = predict(PARAMS, settings, DT, state, u_prev, du0, reference)
    Q, R = settings.Q, settings.R

    def cost9(v):
        y = (pred.y0 + pred.Phi @ v).reshape(N, 3)
        du = (du0 + v).reshape(Nu, 2)
        return float(np.sum(Q * (reference - y) ** 2) + np.sum(R * du**2))

    for _ in range(5):
        v = rng.normal(size=2 * Nu)
        assert pred.qp.objective(v) + cost9(np.zeros(2 * Nu)) == pytest.approx(cost9(v))


# ---------------------------------------------------------------- (3) shapes and row groups


def _pred(settings, seed=3):
    rng = np.random.default_rng(seed)
    N, Nu = settings.horizon, settings.control_horizon
    state, u_prev, du0 = random_case(rng, Nu)
    return predict(PARAMS, settings, DT, state, u_prev, du0, rng.normal(size=(N, 3))), u_prev, du0


def test_all_infinite_limits_give_no_rows():
    pred, _, _ = _pred(make_settings(6, 3))
    qp = pred.qp
    assert qp.W.shape == (6, 6) and qp.c.shape == (6,)
    assert qp.E.shape == (0, 6) and qp.l.shape == (0,) and qp.h.shape == (0,)
    np.testing.assert_allclose(qp.W, qp.W.T, atol=1e-12)
    assert np.linalg.eigvalsh(qp.W).min() > 0


def test_torque_rows_only():
    N, Nu = 6, 3
    pred, u_prev, du0 = _pred(make_settings(N, Nu, tau=(-0.5, 0.5)))
    qp = pred.qp
    assert qp.E.shape == (2 * Nu, 2 * Nu)
    np.testing.assert_array_equal(qp.E, np.kron(np.tril(np.ones((Nu, Nu))), np.eye(2)))
    nominal = (u_prev + np.cumsum(du0.reshape(Nu, 2), axis=0)).reshape(-1)
    np.testing.assert_allclose(qp.l, -0.5 - nominal)
    np.testing.assert_allclose(qp.h, 0.5 - nominal)


def test_one_sided_group_is_kept_with_infinite_other_side():
    Nu = 2
    pred, _, du0 = _pred(make_settings(4, Nu, dtau=([-INF, -0.2], [INF, INF])))
    qp = pred.qp
    np.testing.assert_array_equal(qp.E, np.eye(2 * Nu))
    assert np.all(np.isinf(qp.h))
    np.testing.assert_array_equal(np.isinf(qp.l), [True, False, True, False])
    np.testing.assert_allclose(qp.l[1::2], -0.2 - du0[1::2])


def test_finite_pose_limits_add_phi_rows_in_order():
    N, Nu = 5, 2
    y = (np.array([-INF, -1.0, -INF]), np.array([INF, 1.0, INF]))
    pred, _, du0 = _pred(make_settings(N, Nu, tau=(-0.5, 0.5), dtau=(-0.1, 0.1), y=y))
    qp = pred.qp
    n = 2 * Nu
    assert qp.E.shape == (n + 3 * N + n, n)
    np.testing.assert_array_equal(qp.E[:n], np.kron(np.tril(np.ones((Nu, Nu))), np.eye(2)))
    np.testing.assert_array_equal(qp.E[n : n + 3 * N], pred.Phi)
    np.testing.assert_array_equal(qp.E[n + 3 * N :], np.eye(n))
    lo, hi = qp.l[n : n + 3 * N], qp.h[n : n + 3 * N]
    np.testing.assert_allclose(lo[1::3], -1.0 - pred.y0[1::3])
    np.testing.assert_allclose(hi[1::3], 1.0 - pred.y0[1::3])
    assert np.all(np.isinf(lo[0::3])) and np.all(np.isinf(hi[2::3]))
    np.testing.assert_allclose(qp.l[n + 3 * N :], -0.1 - du0)
    # pose rows only, without the other groups
    pred2, _, _ = _pred(make_settings(N, Nu, y=y))
    np.testing.assert_array_equal(pred2.qp.E, pred2.Phi)


# ------------------------------------------------------------------------ (4) angle wrap


@pytest.mark.parametrize("turns", [1, -1, 3])
def test_reference_heading_wrapped_by_whole_turns_gives_same_qp(turns):
    N, Nu = 6, 2
    settings = make_settings(N, Nu, tau=(-0.5, 0.5), y=(np.full(3, -10.0), np.full(3, 10.0)))
    rng = np.random.default_rng(11)
    state, u_prev, du0 = random_case(rng, Nu)
    reference = rollout(state, u_prev, du0, N, Nu).reshape(N, 3) + rng.normal(0, 0.05, (N, 3))
    shifted = reference.copy()
    shifted[:, 2] += 2 * np.pi * turns
    # also shift only some of the entries
    mixed = reference.copy()
    mixed[::2, 2] -= 2 * np.pi * turns
    a = predict(PARAMS, settings, DT, state, u_prev, du0, reference).qp
    for ref in (shifted, mixed):
        b = predict(PARAMS, settings, DT, state, u_prev, du0, ref).qp
        np.testing.assert_allclose(b.W, a.W, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.c, a.c, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(b.E, a.E)
        np.testing.assert_array_equal(b.l, a.l)
        np.testing.assert_array_equal(b.h, a.h)


def test_prediction_heading_far_from_zero():
    """A robot that has turned many times tracks a wrapped reference without a 2 pi error."""
    N, Nu = 4, 2
    settings = make_settings(N, Nu)
    state = np.array([0.0, 0.0, 10 * np.pi + 0.1, 1.0, 0.0])
    pred = predict(PARAMS, settings, DT, state, np.zeros(2), np.zeros(4), np.zeros((N, 3)))
    ref = pred.y0.reshape(N, 3).copy()
    ref[:, 2] = ref[:, 2] - 10 * np.pi  # the same headings, wrapped
    pred2 = predict(PARAMS, settings, DT, state, np.zeros(2), np.zeros(4), ref)
    np.testing.assert_allclose(pred2.qp.c, 0.0, atol=1e-9)


# ------------------------------------------- (3) move blocking and the formation cost


def blocked_states(state, u_prev, increments, N, starts):
    """Nonlinear plant with move i applied from step starts[i] on: states (N, 5)."""
    values = u_prev + np.cumsum(increments.reshape(len(starts), 2), axis=0)
    s = np.asarray(state, float)
    out = []
    for t in range(N):
        s = step(PARAMS, s, values[np.searchsorted(starts, t, side="right") - 1], DT)
        out.append(s)
    return np.array(out)


def shaped_settings(N=30, Nu=4, frame="slot", speed=(30.0, 1.0), terminal=(0.0,) * 5):
    return dataclasses.replace(
        make_settings(N, Nu, tau=(-0.5, 0.5)),
        Q=np.array([100.0, 500.0, 300.0]),
        move_starts=spread_starts(N, Nu),
        error_frame=frame,
        speed_weights=np.array(speed),
        terminal_weights=np.array(terminal),
    )


def test_spread_starts_double_and_stay_inside_the_horizon():
    assert spread_starts(60, 6) == (0, 1, 3, 7, 15, 30)
    assert spread_starts(20, 3) == (0, 3, 10)
    assert spread_starts(5, 3) == (0, 1, 2)
    assert spread_starts(8, 8) == tuple(range(8))
    assert spread_starts(7, 1) == (0,)
    for N in range(1, 40):
        for Nu in range(1, N + 1):
            starts = spread_starts(N, Nu)
            assert starts[0] == 0 and len(starts) == Nu and starts[-1] < N
            assert all(b > a for a, b in zip(starts, starts[1:], strict=False))


@pytest.mark.parametrize("seed", range(3))
def test_blocked_prediction_matches_the_nonlinear_plant(seed):
    rng = np.random.default_rng(seed)
    settings = shaped_settings()
    starts = settings.derived["starts"]
    state, u_prev, du0 = random_case(rng, 4)
    pred = predict(PARAMS, settings, DT, state, u_prev, du0, rng.normal(size=(30, 3)))
    poses = blocked_states(state, u_prev, du0, 30, starts)[:, :3].reshape(-1)
    np.testing.assert_allclose(pred.y0, poses, atol=1e-12)
    eps = 1e-6
    for i in range(8):
        d = np.zeros(8)
        d[i] = eps
        fd = (
            blocked_states(state, u_prev, du0 + d, 30, starts)[:, :3]
            - blocked_states(state, u_prev, du0 - d, 30, starts)[:, :3]
        ).reshape(-1) / (2 * eps)
        np.testing.assert_allclose(pred.Phi[:, i], fd, atol=1e-7)


def test_unblocked_starts_are_the_paper_prediction_bit_for_bit():
    rng = np.random.default_rng(5)
    plain = make_settings(8, 3)
    blocked = dataclasses.replace(plain, move_starts=(0, 1, 2))
    state, u_prev, du0 = random_case(rng, 3)
    reference = rng.normal(size=(8, 3))
    a = predict(PARAMS, plain, DT, state, u_prev, du0, reference)
    b = predict(PARAMS, blocked, DT, state, u_prev, du0, reference)
    for field in ("W", "c", "E", "l", "h"):
        np.testing.assert_array_equal(getattr(a.qp, field), getattr(b.qp, field))


def formation_cost(settings, state, u_prev, du0, v, pred, references):
    """The cost of docs/FORMATIONS.md written out, for the linear prediction of the poses
    (``y0 + Phi v``) and the plant's speeds (affine in the torques, so exact)."""
    N = settings.horizon
    y = (pred.y0 + pred.Phi @ v).reshape(N, 3)
    rates = blocked_states(state, u_prev, du0 + v, N, settings.derived["starts"])[:, 3:]
    total = 0.0
    for j in range(N):
        r, before = references[j + 1], references[j]
        e = r - y[j]
        e[2] = np.angle(np.exp(1j * e[2]))
        if settings.error_frame == "slot":
            c, s = np.cos(r[2]), np.sin(r[2])
            e[:2] = [c * e[0] + s * e[1], -s * e[0] + c * e[1]]
        speed = ((r[:2] - before[:2]) @ [np.cos(before[2]), np.sin(before[2])]) / DT
        rate = np.clip(np.angle(np.exp(1j * (r[2] - before[2]))) / DT, -1.0, 1.0)
        errors = np.array([*e, speed - rates[j, 0], rate - rates[j, 1]])
        weights = np.array([*settings.Q, *settings.speed_weights])
        if j == N - 1:
            weights = weights + settings.terminal_weights
        total += float(weights @ errors**2)
    total += float(np.tile(settings.R, settings.control_horizon) @ (du0 + v) ** 2)
    return total


@pytest.mark.parametrize("frame", ["slot", "world"])
@pytest.mark.parametrize("terminal", [(0.0,) * 5, (1000.0, 1000.0, 100.0, 10.0, 100.0)])
def test_formation_cost_is_the_qp(frame, terminal):
    rng = np.random.default_rng(11)
    settings = shaped_settings(frame=frame, terminal=terminal)
    state, u_prev, du0 = random_case(rng, 4)
    t = np.arange(31) * DT
    references = np.column_stack([np.cos(0.3 * t) + t, np.sin(0.5 * t), 0.2 + 0.4 * t])
    references[7:, 2] += 0.5  # a corner: a turn rate beyond the 1 rad/s clip
    many = predict(PARAMS, settings, DT, state, u_prev, du0, references)
    base = formation_cost(settings, state, u_prev, du0, np.zeros(8), many, references)
    for _ in range(3):
        v = rng.normal(scale=0.05, size=8)
        quadratic = 0.5 * v @ many.qp.W @ v + many.qp.c @ v
        expected = formation_cost(settings, state, u_prev, du0, v, many, references) - base
        assert quadratic == pytest.approx(expected, rel=1e-8, abs=1e-8)
    assert many.qp.W.shape == (8, 8)


def test_blocked_nominal_is_the_last_plan_one_step_later():
    settings = shaped_settings(N=60, Nu=6)
    starts = np.array(settings.derived["starts"])
    rng = np.random.default_rng(2)
    plan = rng.normal(size=12)
    u_prev = rng.normal(size=2)
    values = u_prev + np.cumsum(plan.reshape(6, 2), axis=0)  # the last plan's moves
    applied = values[0]  # what the last step applied: the next step's u(k-1)
    du0 = nominal_increments(plan, "shifted", settings.shift)
    nominal = applied + np.cumsum(du0.reshape(6, 2), axis=0)
    for b, s in enumerate(starts):
        expected = values[np.searchsorted(starts, s + 1, side="right") - 1]
        np.testing.assert_allclose(nominal[b], expected, atol=1e-14)


def test_plan_poses_are_y0_plus_phi_v_the_same_alone_or_in_a_fleet():
    """``rollout.plan_poses``: the poses ``y0 + Phi v`` (numpy's within rounding), the
    positions alone the poses' first two coordinates exactly, and each robot's the same bits
    computed alone as among 37 others."""
    rng = np.random.default_rng(7)
    R, N, n = 37, 20, 6
    y0 = rng.normal(size=(R, 3 * N)) * 10
    Phi = rng.normal(size=(R, 3 * N, n))
    v = rng.normal(size=(R, n))
    poses = np.empty((R, N, 3))
    plan_poses(y0, Phi, v, poses)
    expected = (y0 + np.einsum("rij,rj->ri", Phi, v)).reshape(R, N, 3)
    np.testing.assert_allclose(poses, expected, rtol=1e-13, atol=1e-12)
    positions = np.empty((R, N, 2))
    plan_poses(y0, Phi, v, positions)
    np.testing.assert_array_equal(positions, poses[..., :2])
    for b in (0, 17, R - 1):
        alone = np.empty((1, N, 3))
        plan_poses(y0[b : b + 1], Phi[b : b + 1], v[b : b + 1], alone)
        np.testing.assert_array_equal(alone[0], poses[b])


@pytest.mark.parametrize("N", [1, 2, 20])
def test_shifted_plans_are_the_numpy_shift_bit_for_bit(N):
    """``rollout.shifted_plans``: the plans shifted one step, the last position extrapolated,
    moved to where each robot is now, the numpy expression's bits; robots without a plan
    left as they were."""
    rng = np.random.default_rng(N)
    R = 23
    plans = rng.normal(size=(R, N, 2)) * 50
    states = rng.normal(size=(R, 5)) * 50
    has = rng.uniform(size=R) < 0.7
    out = np.full((R, N, 2), -7.0)
    shifted_plans(plans, states, has, out)
    expected = np.empty_like(plans)
    expected[:, :-1] = plans[:, 1:]
    expected[:, -1] = 2 * plans[:, -1] - plans[:, -2] if N > 1 else plans[:, -1]
    expected += (states[:, :2] - plans[:, 0])[:, None]
    np.testing.assert_array_equal(out[has], expected[has])
    assert (out[~has] == -7.0).all()
