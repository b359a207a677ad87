"""The compiled loop of the SDN's ``implicit`` method (see ``solvers.sdn``).

Imported by ``solvers.sdn`` at the first ``implicit`` solve of a process, so that importing
the solvers (for ``formcli --help``, ``validate``, ``solvers``) does not import numba. Small
dense linear algebra written out as loops so that numba compiles it without LAPACK calls and
quickly (no array expressions); every function also runs as plain Python without numba.
Numba caches the compiled code on disk (``cache=True``): the first process of a fresh
install compiles, later ones load.
"""

from __future__ import annotations

import numpy as np

from formcli.compiled import aot

# The constants live here, not in solvers.sdn: numba's cache is invalidated when this
# file changes, and compiled code holds the globals' values.
_LMAX = 0.9  # lambda_max of the scaled M is at most this
_RHO = 1e-3  # weight of z in the activation pattern of the implicit step (scaled units)
_MU_MIN, _MU_MAX = 1e-12, 1.0
_LINE_SEARCH = 12
_INFEASIBLE_RATIO = 1e6
_ALLOWANCE_MAX = 1e3  # the rounding allowance's bound, in thresholds (see _implicit_batch)

# status codes of the compiled loop
_SOLVED, _MAX_ITER, _NOT_CONVEX, _INFEASIBLE, _STALLED = range(5)
STATUS_NAMES = {  # used by solvers.sdn, not by the compiled code
    _SOLVED: "solved",
    _MAX_ITER: "max_iter",
    _NOT_CONVEX: "not_strictly_convex",
    _INFEASIBLE: "primal_infeasible",
    _STALLED: "stalled",
}

# Floating-point reassociation (and fused multiply-add) lets LLVM vectorise the kernel's sums;
# no other fast-math flag: the bounds hold infinities and the verdict must see NaN.
_FASTMATH = {"reassoc", "contract"}

try:
    if aot.load() is not None:  # the kernel compiled at install: see the end of the file
        raise ImportError
    from numba import njit as _numba_njit

    def _njit(fn):
        return _numba_njit(cache=True, fastmath=_FASTMATH)(fn)

    def _inner(fn):
        # Called only from compiled code (``_verdict`` from Python as its ``py_func``): no
        # wrappers for calls from Python, which cost a first run about 0.04 s per function.
        return _numba_njit(
            cache=True, fastmath=_FASTMATH, no_cpython_wrapper=True, no_cfunc_wrapper=True
        )(fn)

except ImportError:  # the build's kernel, or no numba (pure Python: slow but correct)

    def _njit(fn):
        return fn

    _inner = _njit


@_inner
def _verdict(qp, n, p, x, z, ev, r):  # pragma: no cover - compiled
    """``||E x - clip(E x - z, l, h)||_inf``, ``||E x||_inf``, primal and dual residuals of
    the QP packed in ``qp`` (``problem.pack``; n variables, p rows); ``E x`` left in ``ev``
    (p), ``W x + c - E' z`` in ``r`` (n)."""
    o_c = n * n
    o_E = o_c + n
    o_l = o_E + p * n
    o_h = o_l + p
    res = 0.0
    ev_norm = 0.0
    primal = 0.0
    for j in range(n):
        t = qp[o_c + j]
        for k in range(n):
            t += qp[j * n + k] * x[k]
        r[j] = t
    for i in range(p):
        row = o_E + i * n
        t = 0.0
        for j in range(n):
            t += qp[row + j] * x[j]
        ev[i] = t
        zi = z[i]
        if zi != 0.0:  # (most rows are inactive; a zero changes no entry of r)
            for j in range(n):
                r[j] -= qp[row + j] * zi
        lo = qp[o_l + i]
        ho = qp[o_h + i]
        # (``not v <= m``, not ``max``: a NaN must carry through, never read as 0)
        v = abs(t - min(max(t - zi, lo), ho))
        if not v <= res:
            res = v
        v = abs(t)
        if not v <= ev_norm:
            ev_norm = v
        primal = max(primal, lo - t, t - ho)
    dual = 0.0
    for j in range(n):
        v = abs(r[j])
        if not v <= dual:
            dual = v
    return res, ev_norm, primal, dual


@_inner
def _chol(A, m):  # pragma: no cover - compiled
    """In-place lower Cholesky factor of ``A[:m, :m]``; False if not numerically PD."""
    for j in range(m):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        A[j, j] = d
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / d
    return True


@_inner
def _forward(L, m, b):  # pragma: no cover - compiled
    for i in range(m):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * b[k]
        b[i] = t / L[i, i]


@_inner
def _backward(L, m, b):  # pragma: no cover - compiled
    for i in range(m - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, m):
            t -= L[k, i] * b[k]
        b[i] = t / L[i, i]


@_inner
def _envelope(y, My, q, l, h):  # pragma: no cover - compiled
    """Forward-backward envelope (unit step) of the scaled dual at ``y``, and ``||F(y)||_2^2``.

    ``phi = 1/2 y'My - q'y + Ev'F + 1/2 ||F||^2 + sigma(y + F)`` with ``sigma(y + F) =
    -g'(g - w)`` (``g = clip(w, l, h)``, ``w = Ev - y``; finite even for infinite bounds).
    """
    val = 0.0
    ff = 0.0
    for i in range(y.size):
        ev = My[i] - q[i]
        w = ev - y[i]
        g = min(max(w, l[i]), h[i])
        f = g - ev
        val += 0.5 * y[i] * (ev - q[i]) + ev * f + 0.5 * f * f - g * (g - w)
        ff += f * f
    return val, ff


@_inner
def _converged(y, My, q, s, lo, ho, atol, rtol):  # pragma: no cover - compiled
    """Is ``z = s y`` within tolerance, measured in the original units?"""
    res = 0.0
    evmax = 0.0
    for i in range(y.size):
        ev = (My[i] - q[i]) / s[i]
        f = min(max(ev - s[i] * y[i], lo[i]), ho[i]) - ev
        res = max(res, abs(f))
        evmax = max(evmax, abs(ev))
    return res <= atol + rtol * max(1.0, evmax)


@_inner
def _mv(Ct, v, out, w):  # pragma: no cover - compiled
    """``out = Ct' Ct v`` (p,) through ``w = Ct v`` (n,): the scaled ``M v`` without ``M``.
    A zero ``v`` (a cold start, no linear rows) gives the same exact zeros without products."""
    n, p = Ct.shape
    zero = True
    for i in range(p):
        out[i] = 0.0
        zero = zero and v[i] == 0.0
    if zero:
        return
    for k in range(n):
        t = 0.0
        for i in range(p):
            t += Ct[k, i] * v[i]
        w[k] = t
        for i in range(p):
            out[i] += t * Ct[k, i]


@_inner
def _dot(Ct, i, j):  # pragma: no cover - compiled
    """``Ct[:, i] . Ct[:, j]``: entry ``(i, j)`` of the scaled ``M``."""
    t = 0.0
    for k in range(Ct.shape[0]):
        t += Ct[k, i] * Ct[k, j]
    return t


@_njit
def _implicit_batch(data, n, p, z0s, atol, rtol, max_iter, dt0, out):  # pragma: no cover
    """The ``implicit`` method on each of B packed QPs of n variables and p rows, into
    ``out`` (B (n + p + 7),), made by the caller (returning new arrays costs more than a
    small solve). Every array is flat (1-D, C-contiguous): a single solve passes the QP's
    own block, its warm start and its output row without a view made for the call.

    ``data`` (B K,), ``K = n n + n + p n + 2 p``: one QP after the other, each packed as
    ``problem.QP`` keeps it: ``W`` (n x n, row-major), ``c`` (n), ``E`` (p x n, row-major),
    ``l`` (p), ``h`` (p). ``out``, per QP: ``x`` (n), ``z`` (p), then the iterations, the
    status code, the residual recomputed from the returned point, its threshold ``atol +
    rtol max(1, ||E x||_inf)`` plus the rounding allowance, the primal and the dual residual
    (``_verdict``), and the rounding allowance (see below; 0 unless the iterations' own test
    decided). ``z0s`` (B
    p,) holds the warm starts; a QP with a non-finite entry starts cold, and so does every
    QP when ``z0s`` is empty.

    One function (not a loop calling a compiled solve): numba compiles a compiled callee on
    its own and again inside its caller, which doubled the first-run compile time. Each
    array is allocated on its own: carving them from one block compiled 1.1 s slower (of
    about 6) and ran no faster.

    Before anything is scaled, the start itself is judged by the verdict (``x = W^-1 (E' z0
    - c)``): a warm start whose active set is still right is returned after a Cholesky of
    ``W`` and a few products, with 0 iterations. Then one linearly implicit step with an
    infinite step size on the start's piece (see below), kept only when the verdict passes.

    ``M`` (p x p) is never formed: with ``L L' = W`` and ``Ct = L^-1 E' S`` (n x p),
    ``S M S = Ct' Ct``, so a product with it costs ``2 p n`` and an entry ``n``; the
    implicit step needs only the saturated rows' block. Every long inner loop runs along
    the rows of ``Ct`` (contiguous, length p).
    """
    width = n + p + 7
    count = out.size // width
    size = n * n + n + p * n + 2 * p
    o_c = n * n
    o_E = o_c + n
    o_l = o_E + p * n
    o_h = o_l + p
    # what every QP's start needs, once per call (the trial step and the iterations make
    # their own when a QP needs them)
    Lw = np.empty((n, n))
    x = np.empty(n)
    w = np.empty(n)
    u = np.empty(n)
    z0 = np.empty(p)
    evs = np.empty(p)
    zs = np.empty(p)
    for q_index in range(count):
        packed = data[q_index * size : (q_index + 1) * size]  # W[i, j] at i n + j
        c = packed[o_c:o_E]
        E = packed[o_E:o_l]  # E[i, j] at i n + j
        lo = packed[o_l:o_h]
        ho = packed[o_h : o_h + p]
        row = out[q_index * width : (q_index + 1) * width]
        cold = True
        if z0s.size == count * p:
            cold = False
            for i in range(p):
                cold = cold or not np.isfinite(z0s[q_index * p + i])
        for i in range(p):
            z0[i] = 0.0 if cold else z0s[q_index * p + i]
        for i in range(n):
            for j in range(n):
                Lw[i, j] = packed[i * n + j]
        if not _chol(Lw, n):
            for i in range(n + p):
                row[i] = np.nan
            row[n + p] = 0
            row[n + p + 1] = _NOT_CONVEX
            row[n + p + 2] = np.inf  # (never within a threshold)
            for i in range(n + p + 3, n + p + 7):
                row[i] = np.nan
            continue
        # One verdict for every answer: the start, then a trial step, then the iterations,
        # each tried only when the one before fails it. Each gives the multipliers zs; the
        # answer is the network's output there, x = W^-1 (E' zs - c). (The verdict and the
        # trial step are written out here, not called: numba compiles a compiled callee on
        # its own and again inside its caller.)
        it = 0
        code = _SOLVED
        for i in range(p):
            zs[i] = z0[i]
        stage = 0
        tighten = 1.0  # of the iterations' own test (see below)
        My = q = s = zs  # (the iterations' own arrays, made in their set-up: read only after it)
        while True:
            for j in range(n):
                x[j] = -c[j]
            for i in range(p):
                zi = zs[i]
                if zi != 0.0:  # (most rows are inactive: a zero changes no entry)
                    for j in range(n):
                        x[j] += E[i * n + j] * zi
            _forward(Lw, n, x)
            _backward(Lw, n, x)
            for i in range(n):
                row[i] = x[i]
            for i in range(p):
                row[n + i] = zs[i]
            res, ev_norm, primal, dual = _verdict(packed, n, p, x, zs, evs, u)
            threshold = atol + rtol * max(1.0, ev_norm)
            allowance = 0.0
            if stage == 2 and code == _SOLVED:
                # The iterations' own test passed on their E v, (M y - q) / s, and the verdict
                # is on E x of the returned x: the same numbers computed another way, which
                # differ by rounding (much, on an ill-conditioned W). The residual moves by at
                # most twice their difference (the clip is 1-Lipschitz), and the threshold by
                # rtol times it: the returned point is held to the threshold plus that much,
                # no tighter than the arithmetic can resolve, and the allowance is reported.
                # At most _ALLOWANCE_MAX thresholds: a QP whose arithmetic cannot resolve
                # that is not solved (it goes on, then stalls).
                delta = 0.0
                for i in range(p):
                    v = abs((My[i] - q[i]) / s[i] - evs[i])
                    if not v <= delta:
                        delta = v
                allowance = min((2.0 + rtol) * delta, _ALLOWANCE_MAX * threshold)
                threshold += allowance
            row[n + p + 6] = allowance
            row[n + p] = it
            row[n + p + 1] = code
            row[n + p + 2] = res
            row[n + p + 3] = threshold
            row[n + p + 4] = primal
            row[n + p + 5] = dual
            if (res <= threshold < np.inf and dual < np.inf) or p == 0:
                break
            if stage == 2:
                if code != _SOLVED:
                    break
                # The iterations' test passed in the scaled units and the returned point's
                # verdict did not (rounding between the two, on an ill-conditioned W): the
                # iterations go on from there with a test ten times tighter, at most twice.
                if it >= max_iter or tighten < 0.05:
                    row[n + p + 1] = _MAX_ITER if it >= max_iter else _STALLED
                    break
                tighten *= 0.1
            if stage == 0:
                # A trial step: the network's linearly implicit Euler step with an infinite
                # step (dt = 1/mu, mu = 0) on the start's piece (its saturated rows S:
                # outside (l, h) at x, or with a multiplier), which lands on that piece's
                # equilibrium: z_S += (E_S W^-1 E_S')^-1 (bound_S - E_S x). None when there
                # is no saturated row, more than n, an infinite bound, or a singular
                # E_S W^-1 E_S'. Kept as one iteration only when the verdict passes.
                stage = 1
                idx = np.empty(p, np.int64)  # rows of S
                m = np.int64(0)  # (typed, not a literal: one compiled _chol)
                for i in range(p):
                    if evs[i] <= lo[i] or (z0[i] > 0.0 and evs[i] < ho[i]):
                        bound = lo[i]
                    elif evs[i] >= ho[i] or z0[i] < 0.0:
                        bound = ho[i]
                    else:
                        continue
                    if m == n or not np.isfinite(bound):
                        m = n + 1
                        break
                    idx[m] = i
                    w[m] = bound - evs[i]  # (evs: E x at the start)
                    m += 1
                if 0 < m <= n:
                    Vt = np.empty((m, n))
                    Ms = np.empty((m, m))
                    for a in range(m):
                        for j in range(n):
                            Vt[a, j] = E[idx[a] * n + j]
                        _forward(Lw, n, Vt[a])  # (L^-1 E_S')'
                        for b in range(a + 1):
                            t = 0.0
                            for j in range(n):
                                t += Vt[a, j] * Vt[b, j]
                            Ms[a, b] = t
                    if _chol(Ms, m):
                        _forward(Ms, m, w)
                        _backward(Ms, m, w)
                        for a in range(m):
                            zs[idx[a]] += w[a]
                        it = 1
                        continue
            if stage != 2:  # (else: on from where the iterations stopped)
                stage = 2
                # The iterations, from the start.
                cb = np.empty(n)
                idx = np.empty(p, np.int64)  # rows of the saturated set
                sat = np.empty(p, np.int64)  # 1 where a row is saturated
                for i in range(n):
                    cb[i] = c[i]  # cb = L^-1 c
                _forward(Lw, n, cb)
                G = np.empty((n, n))
                Ct = np.empty((n, p))
                A = np.empty((p, p))
                A0 = np.empty((p, p))
                s = np.empty(p)
                l = np.empty(p)
                h = np.empty(p)
                y = np.empty(p)
                q = np.empty(p)
                F = np.empty(p)
                d = np.empty(p)
                rhs = np.empty(p)
                g = np.empty(p)
                My = np.empty(p)
                MF = np.empty(p)
                Md = np.empty(p)
                y_try = np.empty(p)
                My_try = np.empty(p)
                step = d
                yd = rhs
                # Ct = L^-1 E' (forward substitution on all p columns at once; scaled below):
                # E W^-1 E' = Ct' Ct before scaling, q = Ct' cb, x = L^-T (Ct y - cb).
                for i in range(n):
                    for j in range(p):
                        Ct[i, j] = E[j * n + i]
                for i in range(n):
                    inv = 1.0 / Lw[i, i]
                    for j in range(p):
                        Ct[i, j] *= inv
                    for k in range(i + 1, n):
                        lk = Lw[k, i]
                        for j in range(p):
                            Ct[k, j] -= lk * Ct[i, j]
                # Row scaling s: unit diagonal (Jacobi), then lambda_max(S M S) <= _LMAX, bounded
                # by min(||G||_F, max row sum of |G|) for G = sum_i s_i^2 c_i c_i' (n x n),
                # which has the nonzero eigenvalues of S M S.
                for i in range(p):
                    s[i] = 0.0
                for k in range(n):
                    for i in range(p):
                        s[i] += Ct[k, i] * Ct[k, i]
                for i in range(p):
                    s[i] = 1.0 / np.sqrt(s[i]) if s[i] > 1e-300 else 1.0
                s2 = g  # (scratch until the iterations)
                for i in range(p):
                    s2[i] = s[i] * s[i]
                for k in range(n):
                    for j in range(k + 1):
                        t = 0.0
                        for i in range(p):
                            t += Ct[k, i] * s2[i] * Ct[j, i]
                        G[k, j] = t
                frob = 0.0
                rowsum = 0.0
                for k in range(n):
                    r = 0.0
                    for j in range(n):
                        v = G[k, j] if j <= k else G[j, k]
                        frob += v * v
                        r += abs(v)
                    rowsum = max(rowsum, r)
                factor = np.sqrt(_LMAX / max(min(np.sqrt(frob), rowsum), 1e-300))
                for i in range(p):
                    s[i] *= factor
                    q[i] = 0.0
                for k in range(n):
                    for i in range(p):
                        Ct[k, i] *= s[i]
                        q[i] += Ct[k, i] * cb[k]
                for i in range(p):
                    l[i] = lo[i] * s[i]
                    h[i] = ho[i] * s[i]
                    y[i] = z0[i] / s[i]
                x_free = 0.0  # ||W^-1 c||_W
                for i in range(n):
                    x_free += cb[i] * cb[i]
                x_free = np.sqrt(x_free)
                sigma = 0.95 * (1.0 - _LMAX) / 2.0

                mu = min(max(1.0 / dt0, _MU_MIN), _MU_MAX)  # dt0: the first implicit step, 1/mu
                last_certificate = False
                it = 0
            code = _MAX_ITER
            while it < max_iter:
                _mv(Ct, y, My, w)  # afresh each step (no drift from the line search's updates)
                # (the start itself failed the verdict above)
                if it > 0 and _converged(y, My, q, s, lo, ho, atol * tighten, rtol * tighten):
                    code = _SOLVED
                    break
                it += 1
                m = np.int64(0)  # (typed, not a literal: one compiled _chol)
                for i in range(p):
                    ev = My[i] - q[i]
                    F[i] = min(max(ev - y[i], l[i]), h[i]) - ev
                    wr = ev - _RHO * y[i]
                    saturated = not (l[i] < wr < h[i])
                    sat[i] = saturated
                    yd[i] = 0.0
                    if saturated:
                        idx[m] = i
                        m += 1
                    else:
                        yd[i] = y[i]
                phi, ff = _envelope(y, My, q, l, h)
                # Linearly implicit Euler step (dt = 1/mu) on the piece with pattern `sat`: d_D =
                # -y_D / (1 + mu) and (M_SS + mu I) d_S = F_S - M_SD d_D; M_SS and M_SD y_D once.
                if m:
                    _mv(Ct, yd, g, w)  # g = M y_D (only its saturated rows are used)
                for a in range(m):
                    ia = idx[a]
                    for b in range(a + 1):
                        A0[a, b] = _dot(Ct, ia, idx[b])
                while True:
                    for i in range(p):
                        d[i] = 0.0 if sat[i] != 0 else -y[i] / (1.0 + mu)
                    for a in range(m):
                        ia = idx[a]
                        ev = My[ia] - q[ia]
                        t = min(max(ev - _RHO * y[ia], l[ia]), h[ia]) - ev
                        rhs[a] = t + g[ia] / (1.0 + mu)
                        for b in range(a + 1):
                            A[a, b] = A0[a, b]
                        A[a, a] += mu
                    if _chol(A, m):
                        break
                    mu = min(mu * 100.0, 1e300)
                _forward(A, m, rhs)
                _backward(A, m, rhs)
                for a in range(m):
                    d[idx[a]] = rhs[a]
                _mv(Ct, F, MF, w)
                _mv(Ct, d, Md, w)
                # Mix with the Euler step until the envelope decreases enough (tau = 0 always does).
                tau = 1.0
                accepted = False
                slack = 1e-13 * max(1.0, abs(phi))
                for ls in range(_LINE_SEARCH):
                    for i in range(p):
                        y_try[i] = y[i] + (1.0 - tau) * F[i] + tau * d[i]
                        My_try[i] = My[i] + (1.0 - tau) * MF[i] + tau * Md[i]
                    if ls == 0 and _converged(
                        y_try, My_try, q, s, lo, ho, atol * tighten, rtol * tighten
                    ):
                        accepted = True
                    else:
                        phi_try, _ = _envelope(y_try, My_try, q, l, h)
                        accepted = phi_try <= phi - sigma * ff + slack
                    if accepted:
                        break
                    tau *= 0.5
                if not accepted:
                    tau = 0.0
                    for i in range(p):
                        y_try[i] = y[i] + F[i]
                        My_try[i] = My[i] + MF[i]
                big = 0.0
                for i in range(p):
                    step[i] = y_try[i] - y[i]
                    big = max(big, abs(step[i]))
                    y[i] = y_try[i]
                if tau == 1.0:
                    mu = max(mu * 0.01, _MU_MIN)
                else:
                    mu = min(mu * 10.0, _MU_MAX)
                # Stalled, or a Farkas certificate of infeasibility (in the original units)?
                if big == 0.0:
                    code = _STALLED
                    break
                if it >= 3:
                    kappa = 0.0
                    for i in range(p):
                        di = step[i] / big
                        if di > 0.0:
                            kappa += l[i] * di
                        elif di < 0.0:
                            kappa += h[i] * di
                    certificate = False
                    if kappa > 0.0:  # (-inf when a needed bound is infinite)
                        etu = 0.0  # ||W^-1/2 E' dz||, without cancellation
                        xk = 0.0  # ||x||_W
                        for k in range(n):
                            tw = 0.0
                            ts = -cb[k]
                            for i in range(p):
                                tw += Ct[k, i] * step[i]
                                ts += Ct[k, i] * y[i]
                            etu += (tw / big) ** 2
                            xk += ts * ts
                        bound = _INFEASIBLE_RATIO * (1.0 + x_free + np.sqrt(xk))
                        certificate = kappa > bound * np.sqrt(etu)
                    if certificate and last_certificate:  # two steps in a row
                        code = _INFEASIBLE
                        break
                    last_certificate = certificate
            for i in range(p):
                zs[i] = s[i] * y[i]


if aot.load() is not None:  # solvers.sdn passes only the arrays it made or checked
    aot.bind(globals(), __name__, unchecked=frozenset({"_implicit_batch"}))
