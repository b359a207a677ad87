"""The robot model and the compiled kernels of the closed loop (numba).

The forward-Euler plant is written once, here: ``rates`` (the continuous dynamics of
``robot``'s docstring), its Jacobian ``rate_jacobian`` next to it, and ``euler_step``. Every
user calls these compiled functions: ``robot.step`` and ``robot.step_jacobians`` (Python), the
MPC prediction ``rollout`` (through ``step_qps``, which builds every robot's QP of a control
step, ``mpc.predict_many``) and the plant of every robot ``plant_steps`` (``closed_loop``). A
change of the model is an edit of ``rates`` and ``rate_jacobian``. They live in this file, not
in ``robot.py``, because numba's cache notices changes of the file a kernel is written in but
not of functions it imports from other files.

``rollout`` builds the nominal trajectory of the plant and the sensitivity ``Phi`` of its
predicted poses to the increments (``mpc.predict``); written with numpy per sample this was
90 % of a closed-loop step. ``tests/model/test_mpc.py`` holds it to finite differences of the
nonlinear model, ``tests/model/test_robot.py`` the Jacobian to finite differences of the step.
"""

from __future__ import annotations

import numpy as np

from formcli.compiled import aot

if aot.load() is not None:  # the kernels compiled at install: see the end of the file
    njit = aot.plain
else:
    try:
        from numba import njit as _numba_njit
    except ImportError:  # pragma: no cover - numba is a dependency; pure Python is correct too
        njit = aot.plain
    else:
        njit = aot.without_unwritable_cache(_numba_njit)


@njit(cache=True, inline="always")
def rates(
    mass: float,
    wheel_radius: float,
    half_axle: float,
    inertia: float,
    psi: float,
    u: float,
    omega: float,
    tau_r: float,
    tau_l: float,
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """The continuous dynamics ``s' = (x', y', psi', u', omega')`` (m/s, m/s, rad/s, m/s²,
    rad/s²) of a robot of constants (kg, m, m, kg·m²) at heading ``psi``, speed ``u`` and turn
    rate ``omega`` under wheel torques ``tau_r``, ``tau_l`` (N·m)."""
    return (
        u * np.cos(psi),
        u * np.sin(psi),
        omega,
        (tau_r + tau_l) / (mass * wheel_radius),
        half_axle * (tau_r - tau_l) / (wheel_radius * inertia),
    )


@njit(cache=True, inline="always")
def rate_jacobian(
    mass: float, wheel_radius: float, half_axle: float, inertia: float, psi: float, u: float
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - compiled
    """The non-constant entries of ``d s'/d s`` and ``d s'/d tau`` of ``rates``.

    Returns ``(dx'/dpsi, dx'/du, dy'/dpsi, dy'/du, du'/dtau_r, domega'/dtau_r)``; besides
    these ``dpsi'/domega = 1``, ``du'/dtau_l = du'/dtau_r`` and
    ``domega'/dtau_l = -domega'/dtau_r``, every other entry is zero.
    """
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    return (
        -u * sin_psi,
        cos_psi,
        u * cos_psi,
        sin_psi,
        1.0 / (mass * wheel_radius),
        half_axle / (wheel_radius * inertia),
    )


@njit(cache=True, inline="always")
def euler_step(
    mass: float,
    wheel_radius: float,
    half_axle: float,
    inertia: float,
    dt: float,
    x: float,
    y: float,
    psi: float,
    u: float,
    omega: float,
    tau_r: float,
    tau_l: float,
) -> tuple[float, float, float, float, float]:  # pragma: no cover - compiled
    """The plant's forward-Euler step ``s + dt s'`` over ``dt`` (s): the next state."""
    dx, dy, dpsi, du, domega = rates(
        mass, wheel_radius, half_axle, inertia, psi, u, omega, tau_r, tau_l
    )
    return x + dt * dx, y + dt * dy, psi + dt * dpsi, u + dt * du, omega + dt * domega


@njit(cache=True, inline="always")
def rollout(
    mass: float,
    wheel_radius: float,
    half_axle: float,
    inertia: float,
    dt: float,
    state: np.ndarray,
    nominal_inputs: np.ndarray,
    horizon: int,
    starts: np.ndarray,
    sens: np.ndarray,
    b: int,
    Phi: np.ndarray,
    y0: np.ndarray,
    Phi_rates: np.ndarray,
    rates0: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Nominal states and their sensitivities over the horizon, with move blocking, written
    into row ``b`` of ``step_qps``'s stacked ``Phi``, ``y0``, ``Phi_rates`` and ``rates0``
    (no array of its own per robot, nor a view of them: each costs a reference count).

    Move i (increment ``v_i``) takes effect at step ``starts[i]`` and stays applied: the
    input of step t is that of the last move started at or before t (held after the last).
    ``starts = 0, 1, ..., Nu-1`` is the paper's unblocked prediction.

    Parameters
    ----------
    mass, wheel_radius, half_axle, inertia : float
        Robot constants (kg, m, m, kg·m²).
    dt : float
        Sample time (s).
    state : ndarray, shape (R, 5)
        States at step k (row b the robot's).
    nominal_inputs : ndarray, shape (Nu, 2)
        Nominal torques of moves 0..Nu-1 (held after).
    horizon : int
        N.
    starts : ndarray of int, shape (Nu,)
        Step of each move, ``0 = s_0 < s_1 < ... < N``.
    sens : ndarray, shape (5, 2Nu)
        Scratch: ``d s(k+t) / d v``, overwritten.
    b : int
        The robot's row of the outputs.
    Phi : ndarray, shape (R, 3N, 2Nu), row b written
        d y(k+j) / d v for the increments v (block (j, i)).
    y0 : ndarray, shape (R, 3N), row b written
        Nominal poses at k+1..k+N.
    Phi_rates : ndarray, shape (R, 2N, 2Nu), row b written
        d [u, omega](k+j) / d v.
    rates0 : ndarray, shape (R, 2N), row b written
        Nominal speeds and turn rates at k+1..k+N.
    """
    control_horizon = nominal_inputs.shape[0]
    m = 2 * control_horizon
    # sens: d s(k+t) / d v, propagated by A = I + dt d s'/d s, B = dt d s'/d tau
    for row in range(5):  # (loops, not np.zeros: one allocation routine less to compile)
        for col in range(m):
            sens[row, col] = 0.0
    applied = 0
    x, y, psi, u, omega = state[b, 0], state[b, 1], state[b, 2], state[b, 3], state[b, 4]
    for t in range(horizon):
        dxdpsi, dxdu, dydpsi, dydu, gain_speed, gain_turn = rate_jacobian(
            mass, wheel_radius, half_axle, inertia, psi, u
        )
        b_speed, b_turn = dt * gain_speed, dt * gain_turn
        while applied + 1 < control_horizon and starts[applied + 1] <= t:
            applied += 1
        for col in range(m):
            s0, s1, s2, s3, s4 = (
                sens[0, col],
                sens[1, col],
                sens[2, col],
                sens[3, col],
                sens[4, col],
            )
            sens[0, col] = s0 + dt * (dxdpsi * s2 + dxdu * s3)
            sens[1, col] = s1 + dt * (dydpsi * s2 + dydu * s3)
            sens[2, col] = s2 + dt * s4
        for block in range(applied + 1):
            sens[3, 2 * block] += b_speed
            sens[3, 2 * block + 1] += b_speed
            sens[4, 2 * block] += b_turn
            sens[4, 2 * block + 1] -= b_turn
        x, y, psi, u, omega = euler_step(
            mass,
            wheel_radius,
            half_axle,
            inertia,
            dt,
            x,
            y,
            psi,
            u,
            omega,
            nominal_inputs[applied, 0],
            nominal_inputs[applied, 1],
        )
        for row in range(3):
            for col in range(m):
                Phi[b, 3 * t + row, col] = sens[row, col]
        y0[b, 3 * t] = x
        y0[b, 3 * t + 1] = y
        y0[b, 3 * t + 2] = psi
        for col in range(m):
            Phi_rates[b, 2 * t, col] = sens[3, col]
            Phi_rates[b, 2 * t + 1, col] = sens[4, col]
        rates0[b, 2 * t] = u
        rates0[b, 2 * t + 1] = omega


#: Robots whose costs ``shaped_cost`` sums side by side: one AVX2 register of float64s, so
#: each multiply and add of the cost is one vector instruction for four robots. (The sums of
#: ``shaped_cost`` are written out for exactly four lanes.)
LANES = 4


@njit(cache=True, inline="always")
def shaped_cost(
    first: int,
    lanes: int,
    Phi: np.ndarray,
    y0: np.ndarray,
    Phi_rates: np.ndarray,
    rates0: np.ndarray,
    references: np.ndarray,
    q: np.ndarray,
    r_diag: np.ndarray,
    du0: np.ndarray,
    slot: bool,
    speed_w: np.ndarray,
    terminal_w: np.ndarray,
    dt: float,
    omega_clip: float,
    W: np.ndarray,
    c: np.ndarray,
    rows: np.ndarray,
    errors: np.ndarray,
    W_lanes: np.ndarray,
    c_lanes: np.ndarray,
    lane_scratch: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``W``, ``c`` of the MPC's cost over the horizon of robots ``first .. first + lanes -
    1`` (``lanes <= LANES``), written into their rows of ``W`` and ``c``: ``W = 2 (Phi' Q Phi
    + R)`` and ``c = -2 Phi' Q (r - y0) + 2 R du0`` of cost (9), with the terms of the
    formation cost (``MPCSettings``: ``error_frame``, ``speed_weights``,
    ``terminal_weights``).

    Cost (9) is the case ``slot=False`` with zero speed and terminal weights (a zero weight's
    row is skipped: nothing of it enters ``W`` or ``c``, and its error is not computed). One
    cost function for both, not two: numba compiles both branches of a runtime choice, and
    each function it compiles costs a first run a fraction of a second to a second.

    Per step j = 1..N: the pose errors ``r_j - y_j`` (the reference's heading first shifted
    by whole turns to lie within pi of the predicted one, so that a wrapped reference does
    not ask for a full turn), in the world frame or
    (``slot``) rotated into the frame of ``r_j`` (along-track, cross-track), weighted by
    ``q`` (3,); the speed and turn-rate errors against the reference's own, the finite
    differences ``((r_j - r_{j-1}) . heading(r_{j-1})) / dt`` and ``wrap(psi_j - psi_{j-1}) /
    dt`` (clipped to ``omega_clip`` rad/s: a sharp corner is not a turn rate to track),
    weighted by ``speed_w`` (2,); at j = N the five errors gain ``terminal_w`` (5,).

    Each weighted error ``e`` of row ``a`` (``a v`` its change) adds ``2 (w a_i) a_j`` to
    ``W_ij`` (i <= j, the upper triangle, mirrored at the end) and ``-2 (w a_i) e`` to
    ``c_i``, in the order of the steps and the five errors: every robot's own sums, in the
    same order whatever robots share the lanes (a robot's QP does not depend on the batch).

    Parameters
    ----------
    first, lanes : int
        The robots, ``first .. first + lanes - 1``.
    Phi, y0 : ndarray, shapes (R, 3N, n), (R, 3N)
        Pose sensitivities and nominal poses (``rollout``).
    Phi_rates, rates0 : ndarray, shapes (R, 2N, n), (R, 2N)
        Speed and turn-rate sensitivities and nominal values.
    references : ndarray, shape (R, N + 1, 3)
        Row 0 the pose to be at now, rows 1..N the poses to track.
    W, c : ndarray, shapes (R, n, n), (R, n), written (the robots' rows)
    rows, errors, W_lanes, c_lanes, lane_scratch : ndarray, shapes (5, n, LANES), (5,
        LANES), (n, n, LANES), (n, LANES), (2, LANES)
        Scratch, overwritten.
    """
    n = Phi.shape[2]
    N = Phi.shape[1] // 3
    for i in range(n):  # (loops, not np.zeros: one allocation routine less to compile)
        for lane in range(LANES):
            c_lanes[i, lane] = 0.0
        for j in range(n):
            for lane in range(LANES):
                W_lanes[i, j, lane] = 0.0
    # the reference's heading (cosine, sine) at step t, for the speed error of step t + 1:
    # each heading's cosine and sine computed once, for its slot frame and the next speed
    tracks_speed = speed_w[0] != 0.0 or terminal_w[3] != 0.0
    tracks_turn = speed_w[1] != 0.0 or terminal_w[4] != 0.0
    cos_before, sin_before = lane_scratch[0], lane_scratch[1]
    if tracks_speed:
        for lane in range(lanes):
            heading = references[first + lane, 0, 2]
            cos_before[lane], sin_before[lane] = np.cos(heading), np.sin(heading)
    for t in range(N):
        last = t == N - 1
        for lane in range(LANES):
            b = first + lane if lane < lanes else first  # (a spare lane repeats the first)
            ex = references[b, t + 1, 0] - y0[b, 3 * t]
            ey = references[b, t + 1, 1] - y0[b, 3 * t + 1]
            d = references[b, t + 1, 2] - y0[b, 3 * t + 2]
            errors[2, lane] = np.pi - np.mod(np.pi - d, 2 * np.pi)
            if slot or tracks_speed:
                ch, sh = np.cos(references[b, t + 1, 2]), np.sin(references[b, t + 1, 2])
            else:
                ch, sh = 1.0, 0.0
            if slot:
                errors[0, lane], errors[1, lane] = ch * ex + sh * ey, -sh * ex + ch * ey
                for i in range(n):
                    rows[0, i, lane] = ch * Phi[b, 3 * t, i] + sh * Phi[b, 3 * t + 1, i]
                    rows[1, i, lane] = -sh * Phi[b, 3 * t, i] + ch * Phi[b, 3 * t + 1, i]
            else:
                errors[0, lane], errors[1, lane] = ex, ey
                for i in range(n):
                    rows[0, i, lane] = Phi[b, 3 * t, i]
                    rows[1, i, lane] = Phi[b, 3 * t + 1, i]
            for i in range(n):
                rows[2, i, lane] = Phi[b, 3 * t + 2, i]
            if tracks_speed:
                speed = (
                    (references[b, t + 1, 0] - references[b, t, 0]) * cos_before[lane]
                    + (references[b, t + 1, 1] - references[b, t, 1]) * sin_before[lane]
                ) / dt
                errors[3, lane] = speed - rates0[b, 2 * t]
                for i in range(n):
                    rows[3, i, lane] = Phi_rates[b, 2 * t, i]
                cos_before[lane], sin_before[lane] = ch, sh
            if tracks_turn:
                turn = references[b, t + 1, 2] - references[b, t, 2]
                rate = min(
                    max((np.pi - np.mod(np.pi - turn, 2 * np.pi)) / dt, -omega_clip), omega_clip
                )
                errors[4, lane] = rate - rates0[b, 2 * t + 1]
                for i in range(n):
                    rows[4, i, lane] = Phi_rates[b, 2 * t + 1, i]
        for k in range(5):
            weight = (q[k] if k < 3 else speed_w[k - 3]) + (terminal_w[k] if last else 0.0)
            if weight == 0.0:
                continue
            # the lanes written out, each ``2 w a_i`` a scalar: numba's loop over a scratch
            # array of them reloaded it at every j (it cannot tell the arrays apart)
            e0, e1, e2, e3 = errors[k, 0], errors[k, 1], errors[k, 2], errors[k, 3]
            for i in range(n):
                t0 = 2.0 * (weight * rows[k, i, 0])
                t1 = 2.0 * (weight * rows[k, i, 1])
                t2 = 2.0 * (weight * rows[k, i, 2])
                t3 = 2.0 * (weight * rows[k, i, 3])
                c_lanes[i, 0] -= t0 * e0
                c_lanes[i, 1] -= t1 * e1
                c_lanes[i, 2] -= t2 * e2
                c_lanes[i, 3] -= t3 * e3
                for j in range(i, n):
                    W_lanes[i, j, 0] += t0 * rows[k, j, 0]
                    W_lanes[i, j, 1] += t1 * rows[k, j, 1]
                    W_lanes[i, j, 2] += t2 * rows[k, j, 2]
                    W_lanes[i, j, 3] += t3 * rows[k, j, 3]
    # the increment penalty (du0 + v)' R (du0 + v), and W's upper triangle mirrored
    for lane in range(lanes):
        b = first + lane
        for i in range(n):
            c[b, i] = c_lanes[i, lane] + 2.0 * r_diag[i] * du0[b, i]
            for j in range(i, n):
                W[b, i, j] = W_lanes[i, j, lane]
            W[b, i, i] += 2.0 * r_diag[i]
            for j in range(i):
                W[b, i, j] = W[b, j, i]


@njit(cache=True)
def step_qps(
    consts: np.ndarray,
    dt: float,
    states: np.ndarray,
    u_prev: np.ndarray,
    du0: np.ndarray,
    references: np.ndarray,
    r_diag: np.ndarray,
    bounds: np.ndarray,
    tau_rows: bool,
    dtau_rows: bool,
    starts: np.ndarray,
    slot: bool,
    q: np.ndarray,
    speed_w: np.ndarray,
    terminal_w: np.ndarray,
    omega_clip: float,
) -> tuple:  # pragma: no cover - compiled
    """Every robot's QP of one step but its output rows: ``rollout``, ``shaped_cost``, then
    the torque and increment bounds in that row order, robot by robot (``mpc.predict_many``
    adds the output rows, which ``y0`` and ``Phi`` give).

    Parameters
    ----------
    consts : ndarray, shape (R, 4)
        Mass, wheel radius, half axle and inertia of each robot.
    dt : float
        Sample time (s).
    states : ndarray, shape (R, 5)
    u_prev : ndarray, shape (R, 2)
        Torques applied during the previous step.
    du0 : ndarray, shape (R, 2Nu)
        Nominal increments.
    references : ndarray, shape (R, N + 1, 3)
        Row 0 is the pose to be at now (for the speed terms), rows 1..N the poses to track.
    r_diag : ndarray, shape (2Nu,)
        Tiled increment weights (``MPCSettings.derived``).
    bounds : ndarray, shape (4, 2Nu)
        Tiled torque lower/upper and increment lower/upper limits.
    tau_rows, dtau_rows : bool
        Whether the torque and increment row groups are present.
    starts : ndarray of int, shape (Nu,)
        Steps of the moves (``rollout``).
    slot, q, speed_w, terminal_w, omega_clip
        The cost's frame and weights (``shaped_cost``).

    Returns
    -------
    W, c, lower, upper, y0, Phi, rates0, Phi_rates : ndarray
        Shapes (R, 2Nu, 2Nu), (R, 2Nu), (R, p), (R, p), (R, 3N), (R, 3N, 2Nu), (R, 2N),
        (R, 2N, 2Nu): ``rates0`` and ``Phi_rates`` the nominal speeds and turn rates and their
        sensitivities (``rollout``), for the speed and turn-rate limits.
    finite : ndarray of bool, shape (R,)
        True for a robot whose state, references, ``W`` and ``c`` are finite, whose bounds
        are not NaN and whose every lower bound is at most its upper bound (``QP``'s checks).
    """
    count, nv = du0.shape
    control_horizon = nv // 2
    horizon = references.shape[1] - 1
    p = (nv if tau_rows else 0) + (nv if dtau_rows else 0)
    W = np.empty((count, nv, nv))
    c = np.empty((count, nv))
    lower = np.empty((count, p))
    upper = np.empty((count, p))
    y0s = np.empty((count, 3 * horizon))
    Phis = np.empty((count, 3 * horizon, nv))
    rates0s = np.empty((count, 2 * horizon))
    Phi_ratess = np.empty((count, 2 * horizon, nv))
    finite = np.empty(count, dtype=np.bool_)
    # scratch of one robot (nominal, sens) or of LANES robots (the cost's) at a time; their
    # rollouts and costs go straight into the outputs
    nominal = np.empty((control_horizon, 2))
    sens = np.empty((5, nv))
    rows = np.empty((5, nv, LANES))
    errors = np.empty((5, LANES))
    W_lanes = np.empty((nv, nv, LANES))
    c_lanes = np.empty((nv, LANES))
    lane_scratch = np.empty((2, LANES))
    for first in range(0, count, LANES):
        lanes = min(LANES, count - first)
        for b in range(first, first + lanes):
            # u_prev + cumsum(du0): the nominal inputs, also the nominal of the torque rows
            acc_r, acc_l = du0[b, 0], du0[b, 1]
            for i in range(control_horizon):
                if i:
                    acc_r += du0[b, 2 * i]
                    acc_l += du0[b, 2 * i + 1]
                nominal[i, 0] = u_prev[b, 0] + acc_r
                nominal[i, 1] = u_prev[b, 1] + acc_l
            rollout(
                consts[b, 0],
                consts[b, 1],
                consts[b, 2],
                consts[b, 3],
                dt,
                states,
                nominal,
                horizon,
                starts,
                sens,
                b,
                Phis,
                y0s,
                Phi_ratess,
                rates0s,
            )
            # ok: QP's checks (finite state and references; the bounds below; W and c after
            # the cost), in loops (iterating .flat compiles an iterator per array type)
            ok = True
            for i in range(states.shape[1]):
                if not np.isfinite(states[b, i]):
                    ok = False
            for j in range(horizon + 1):
                for i in range(3):
                    if not np.isfinite(references[b, j, i]):
                        ok = False
            row = 0
            if tau_rows:
                for i in range(nv):
                    lower[b, i] = bounds[0, i] - nominal[i // 2, i % 2]
                    upper[b, i] = bounds[1, i] - nominal[i // 2, i % 2]
                row = nv
            if dtau_rows:
                for i in range(nv):
                    lower[b, row + i] = bounds[2, i] - du0[b, i]
                    upper[b, row + i] = bounds[3, i] - du0[b, i]
            for i in range(p):
                if not lower[b, i] <= upper[b, i]:  # NaN, or crossed bounds
                    ok = False
            finite[b] = ok
        shaped_cost(
            first,
            lanes,
            Phis,
            y0s,
            Phi_ratess,
            rates0s,
            references,
            q,
            r_diag,
            du0,
            slot,
            speed_w,
            terminal_w,
            dt,
            omega_clip,
            W,
            c,
            rows,
            errors,
            W_lanes,
            c_lanes,
            lane_scratch,
        )
        for b in range(first, first + lanes):
            ok = finite[b]
            for i in range(nv):
                if not np.isfinite(c[b, i]):
                    ok = False
                for j in range(nv):
                    if not np.isfinite(W[b, i, j]):
                        ok = False
            finite[b] = ok
    return W, c, lower, upper, y0s, Phis, rates0s, Phi_ratess, finite


@njit(cache=True)
def plant_steps(
    consts: np.ndarray, states: np.ndarray, torques: np.ndarray, dt: float
) -> np.ndarray:  # pragma: no cover - compiled
    """``euler_step`` of every robot: constants (R, 4), states (R, 5), torques (R, 2) -> (R, 5)."""
    out = np.empty(states.shape)  # (the allocation step_qps compiles; not np.empty_like)
    for b in range(states.shape[0]):
        step = euler_step(
            consts[b, 0],
            consts[b, 1],
            consts[b, 2],
            consts[b, 3],
            dt,
            states[b, 0],
            states[b, 1],
            states[b, 2],
            states[b, 3],
            states[b, 4],
            torques[b, 0],
            torques[b, 1],
        )
        for i in range(5):
            out[b, i] = step[i]
    return out


@njit(cache=True)
def plan_poses(
    y0: np.ndarray, Phi: np.ndarray, v: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The first ``k`` coordinates of every pose of R robots' plans, ``y0 + Phi v``, written
    into ``out``: y0 (R, 3N), Phi (R, 3N, n), v (R, n), out (R, N, k), k <= 3 (2: the
    positions alone). Each entry is ``y0`` plus the sum of ``Phi v`` in the order of the
    variables, whatever the number of robots (one robot's plan is the same number alone or
    in a fleet)."""
    count, n = v.shape
    horizon, k = out.shape[1], out.shape[2]
    for b in range(count):
        for t in range(horizon):
            for c in range(k):
                row = 3 * t + c
                total = 0.0
                for j in range(n):
                    total += Phi[b, row, j] * v[b, j]
                out[b, t, c] = y0[b, row] + total


@njit(cache=True)
def shifted_plans(
    plans: np.ndarray, states: np.ndarray, has: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Each robot's last plan as the others see it one step later, for the robots with one
    (``has``): its positions (R, N, 2) shifted by one step, the last one extrapolated
    (``2 p[N-1] - p[N-2]``), and moved by where the robot is now (``states`` (R, 5)) less
    where the plan began, written into ``out`` (R, N, 2); the other robots' rows are left
    as they are. The operations of the numpy expression they replace, in its order."""
    count, horizon = plans.shape[0], plans.shape[1]
    for b in range(count):
        if not has[b]:
            continue
        for c in range(2):
            offset = states[b, c] - plans[b, 0, c]
            for t in range(horizon - 1):
                out[b, t, c] = plans[b, t + 1, c] + offset
            if horizon > 1:
                last = 2 * plans[b, horizon - 1, c] - plans[b, horizon - 2, c]
            else:
                last = plans[b, horizon - 1, c]
            out[b, horizon - 1, c] = last + offset


if aot.load() is not None:
    aot.bind(globals(), __name__)
