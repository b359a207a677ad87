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
# A row depends on the saturated ones when the square of its new pivot is at most this
# fraction of ||L^-1 E_i'||^2 (the sine of its angle to their span below 1e-5)
_DEPENDENT = 1e-10
_COLD_PIECE = 2  # a cold start's first piece: the rows its output breaks, if at most this many
_PHASE_CAP = 4  # the active-set phase's iterations, at most this many per row (then the
# accelerated iterations go on from where it stopped)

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

    _numba_njit = aot.without_unwritable_cache(_numba_njit)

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
def _verdict(W, c, E, l, h, x, z, ev, r):  # pragma: no cover - compiled
    """``||E x - clip(E x - z, l, h)||_inf``, ``||E x||_inf``, primal and dual residuals of
    the QP ``W`` (n x n), ``c`` (n), ``E`` (p x n), ``l``, ``h`` (p); ``E x`` left in ``ev``
    (p), ``W x + c - E' z`` in ``r`` (n).

    The kernels take ``W`` and ``E`` as 2-D views of the packed QP, made once per QP (a
    view costs about 40 ns), and never index the packed block by a computed flat index:
    numba must allow for a negative one, and that check keeps LLVM from vectorising the
    row products (4x slower on the safety QPs' 85-103 rows)."""
    n = c.size
    p = l.size
    res = 0.0
    ev_norm = 0.0
    primal = 0.0
    for j in range(n):
        t = c[j]
        for k in range(n):
            t += W[j, k] * x[k]
        r[j] = t
    for i in range(p):
        t = 0.0
        for j in range(n):
            t += E[i, j] * x[j]
        ev[i] = t
        zi = z[i]
        if zi != 0.0:  # (most rows are inactive; a zero changes no entry of r)
            for j in range(n):
                r[j] -= E[i, j] * zi
        lo = l[i]
        ho = h[i]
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
    """``b = L'^-1 b`` (the rows of ``L`` read along, contiguous)."""
    for i in range(m - 1, -1, -1):
        bi = b[i] / L[i, i]
        b[i] = bi
        for k in range(i):
            b[k] -= L[i, k] * bi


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


@_inner
def _grow(Lm, m, Vt, v, r):  # pragma: no cover - compiled
    """``r = Lm^-1 (Vt[:m] v)``: the new row of the Cholesky factor ``Lm`` of the saturated
    rows' block ``E_S W^-1 E_S'`` when the row with ``L^-1 E_j' = v`` joins them; returns
    the square of its new diagonal entry, ``v'v - r'r`` (0 when the row depends on the
    others), and ``v'v``."""
    n = v.size
    vv = 0.0
    for k in range(n):
        vv += v[k] * v[k]
    for a in range(m):
        t = 0.0
        for k in range(n):
            t += Vt[a, k] * v[k]
        r[a] = t
    _forward(Lm, m, r)
    rr = 0.0
    for a in range(m):
        rr += r[a] * r[a]
    return vv - rr, vv


@_inner
def _join(Lm, m, Vt, v, r, d2, rows, member, bound, sign, i, lo, ho, side):  # pragma: no cover
    """Saturate row ``i`` at its lower (``side`` +1) or upper (-1) bound ``lo`` / ``ho``
    as member ``m`` of the saturated set: the factor ``Lm`` of ``E_S W^-1 E_S'`` gains the
    row ``[r, sqrt(d2)]`` (``_grow``), ``Vt`` the row ``v = L^-1 E_i'``. Returns ``m + 1``."""
    for a in range(m):
        Lm[m, a] = r[a]
    Lm[m, m] = np.sqrt(d2)
    for j in range(v.size):
        Vt[m, j] = v[j]
    rows[m] = i
    member[i] = 1
    bound[m] = lo if side > 0 else ho
    sign[m] = 0 if lo == ho else side
    return m + 1


@_inner
def _drop(Lm, m, k, Vt, rows, bound, sign, zS, member):  # pragma: no cover - compiled
    """Release member ``k`` of the ``m`` saturated rows: its row of the factor ``Lm`` of
    ``E_S W^-1 E_S'`` goes, and Givens rotations of the columns restore the lower-triangular
    form (``Lm Lm'`` is then the block of the others: O(m^2), no refactoring); its entries
    of ``Vt``, ``rows``, ``bound``, ``sign`` and ``zS`` go too. Returns ``m - 1``."""
    n = Vt.shape[1]
    member[rows[k]] = 0
    for a in range(k, m - 1):
        for b in range(a + 2):
            Lm[a, b] = Lm[a + 1, b]
        for j in range(n):
            Vt[a, j] = Vt[a + 1, j]
        rows[a] = rows[a + 1]
        bound[a] = bound[a + 1]
        sign[a] = sign[a + 1]
        zS[a] = zS[a + 1]
    for a in range(k, m - 1):  # entry (a, a + 1) of the shifted rows rotated into (a, a)
        f = Lm[a, a]
        g = Lm[a, a + 1]
        rho = np.sqrt(f * f + g * g)
        cs = f / rho
        sn = g / rho
        for b in range(a, m - 1):
            u = Lm[b, a]
            w = Lm[b, a + 1]
            Lm[b, a] = cs * u + sn * w
            Lm[b, a + 1] = cs * w - sn * u
        Lm[a, a + 1] = 0.0
    return m - 1


@_inner
def _row_norm(E, n, i, norms):  # pragma: no cover - compiled
    """``||E_i||_2`` (1 for a zero row), kept in ``norms[i]`` (0 until computed)."""
    if norms[i] == 0.0:
        t = 0.0
        for j in range(n):
            t += E[i, j] * E[i, j]
        norms[i] = np.sqrt(t) if t > 0.0 else 1.0
    return norms[i]


@_inner
def _rows_times(E, n, p, x, ev):  # pragma: no cover - compiled
    """``ev = E x`` (``E`` p x n)."""
    for i in range(p):
        t = 0.0
        for j in range(n):
            t += E[i, j] * x[j]
        ev[i] = t


@_inner
def _piece(E, n, p, Lw, Lm, m, Vt, bound, cb, zS, xt, x, ev):  # pragma: no cover - compiled
    """The equilibrium of the linear piece whose saturated rows are the ``m`` of the
    factor: ``zS = (E_S W^-1 E_S')^-1 (bound_S + E_S W^-1 c)`` (the other multipliers 0),
    its output ``x = W^-1 (E_S' zS - c)`` (and ``xt = L' x``) and ``ev = E x``."""
    for a in range(m):
        t = bound[a]
        for j in range(n):
            t += Vt[a, j] * cb[j]
        zS[a] = t
    _forward(Lm, m, zS)
    _backward(Lm, m, zS)
    for j in range(n):
        xt[j] = -cb[j]
    for a in range(m):
        za = zS[a]
        for j in range(n):
            xt[j] += Vt[a, j] * za
    for j in range(n):
        x[j] = xt[j]
    _backward(Lw, n, x)
    _rows_times(E, n, p, x, ev)


@_inner
def _workspace(n, p):  # pragma: no cover - compiled
    """Entries of the float and the int work space of ``_active_set``."""
    n1 = n + 1
    return n1 * n1 + n1 * n + 3 * n1 + 4 * n + 3 * p, 2 * n1 + 2 * p


@_inner
def _active_set(E, l, h, c, Lw, z0, ev0, zs, atol, rtol, cap, fw, iw):  # pragma: no cover
    """The network's equilibrium found piece by piece (``solvers.sdn``, "the active-set
    phase") of the QP ``E`` (p x n), ``l``, ``h`` (p), ``c`` (n) and ``Lw``, the Cholesky
    factor of ``W``: ``zs`` (p) gets the multipliers it ends at; returns ``(iterations, final)``,
    ``final`` the number of saturated rows for ``_refresh`` when its own test found no
    bound broken by more than half the threshold after moves, else -1 (also when it gave
    up: ``cap`` iterations, or a row it must saturate depends on the saturated ones and no
    multiplier can be released: infeasible, or degenerate beyond this phase).

    ``ev0``: ``E x`` at the start ``z0``; ``fw``,
    ``iw``: float and int work space of ``_workspace(n, p)`` entries. Each
    iteration is one change of the activation pattern: the first lands on the equilibrium
    of the start's piece; one releases every saturated row whose multiplier has the wrong
    sign and lands on the equilibrium of the smaller piece; the others move the multipliers
    along the current piece towards the most broken row's bound, up to the equilibrium of
    the piece with that row saturated (a full step), or up to the boundary where a
    saturated row's multiplier reaches zero (a partial step: that row is released, and the
    move goes on)."""
    p, n = E.shape
    # (views of the caller's two blocks: one allocation each per call, not 21 per QP)
    n1 = n + 1
    Lm = fw[: n1 * n1].reshape((n1, n1))  # Cholesky factor of E_S W^-1 E_S' (S: saturated)
    at = n1 * n1
    Vt = fw[at : at + n1 * n].reshape((n1, n))  # row a: L^-1 E_S[a]'
    at += n1 * n
    bound = fw[at : at + n1]
    zS = fw[at + n1 : at + 2 * n1]
    r = fw[at + 2 * n1 : at + 3 * n1]
    at += 3 * n1
    v = fw[at : at + n]
    cb = fw[at + n : at + 2 * n]
    x = fw[at + 2 * n : at + 3 * n]
    xt = fw[at + 3 * n : at + 4 * n]  # L' x
    at += 4 * n
    key = fw[at : at + p]
    ev = fw[at + p : at + 2 * p]
    enorm = fw[at + 2 * p : at + 3 * p]
    rows = iw[:n1]  # S, in the factor's order
    sign = iw[n1 : 2 * n1]  # +1 lower (z >= 0), -1 upper (z <= 0), 0 equality
    member = iw[2 * n1 : 2 * n1 + p]
    order = iw[2 * n1 + p : 2 * n1 + 2 * p]
    evmax = 0.0
    for i in range(p):
        member[i] = 0
        enorm[i] = 0.0  # ||E_i||, computed when first needed
        evmax = max(evmax, abs(ev0[i]))
    for j in range(n):
        cb[j] = c[j]
    _forward(Lw, n, cb)  # L^-1 c
    # The start's piece: the rows with a multiplier beyond the threshold (a converged
    # answer leaves up to that much on inactive rows), or, for a start without any (cold),
    # the rows the start's output breaks; the largest first.
    threshold = atol + rtol * max(1.0, evmax)
    warm = False
    for i in range(p):
        warm = warm or abs(z0[i]) > threshold
    count = 0
    for i in range(p):
        lo = l[i]
        ho = h[i]
        if warm:
            t = abs(z0[i]) * _row_norm(E, n, i, enorm)
            ok = (z0[i] > threshold and lo > -np.inf) or (z0[i] < -threshold and ho < np.inf)
        else:
            t = max(lo - ev0[i], ev0[i] - ho)
            ok = t > 0.0
            if ok:
                t /= _row_norm(E, n, i, enorm)
        if ok:
            a = count  # (insertion: largest first)
            while a > 0 and key[a - 1] < t:
                key[a] = key[a - 1]
                order[a] = order[a - 1]
                a -= 1
            key[a] = t
            order[a] = i
            count += 1
    if not warm and count > _COLD_PIECE:
        count = 0  # (a cold start breaking many rows: from the unconstrained optimum)
    m = 0
    for c_index in range(count):
        if m == n:
            break
        i = order[c_index]
        lo = l[i]
        ho = h[i]
        s = (1 if z0[i] > 0.0 else -1) if warm else (1 if ev0[i] < lo else -1)
        for j in range(n):
            v[j] = E[i, j]
        _forward(Lw, n, v)
        d2, vv = _grow(Lm, m, Vt, v, r)
        if not d2 > _DEPENDENT * vv:
            continue  # (depends on the rows before it: its bound follows from theirs, or not)
        m = _join(Lm, m, Vt, v, r, d2, rows, member, bound, sign, i, lo, ho, s)
    it = 0
    while it < cap:  # the start's piece, and smaller ones until every sign is right
        it += 1
        _piece(E, n, p, Lw, Lm, m, Vt, bound, cb, zS, xt, x, ev)
        wrong = False
        for a in range(m):
            wrong = wrong or sign[a] * zS[a] < 0.0
        if not wrong:
            break
        a = 0
        while a < m:
            if sign[a] * zS[a] < 0.0:
                m = _drop(Lm, m, a, Vt, rows, bound, sign, zS, member)
            else:
                a += 1
    code = 1
    moved = False  # along a piece since its equilibrium was computed
    stale = False  # ev no longer E x
    target = -1  # the row being saturated, or none
    zt = 0.0  # its multiplier so far
    bt = 0.0  # its bound
    et = 0.0  # its row value E_t x
    st = 0  # its side: +1 lower, -1 upper
    while it < cap:
        if target < 0:  # the most broken row outside S (relative to its row's norm)
            if stale:  # x = L^-T xt, E x
                for j in range(n):
                    x[j] = xt[j]
                _backward(Lw, n, x)
                _rows_times(E, n, p, x, ev)
                stale = False
            evmax = 0.0
            if rtol != 0.0:
                for i in range(p):
                    evmax = max(evmax, abs(ev[i]))
            tol = 0.5 * (atol + rtol * max(1.0, evmax))
            best = 0.0
            for i in range(p):
                t = max(l[i] - ev[i], ev[i] - h[i])
                if t > tol and member[i] == 0:
                    t /= _row_norm(E, n, i, enorm)
                    if t > best:
                        best = t
                        target = i
            if target < 0:
                code = 0
                break
            lo = l[target]
            et = ev[target]
            st = 1 if et < lo else -1
            bt = lo if st > 0 else h[target]
            zt = 0.0
            for j in range(n):
                v[j] = E[target, j]
            _forward(Lw, n, v)
        it += 1
        # The move: the target's multiplier grows (on its side st), S's rows stay at their
        # bounds: dz_S = -(E_S W^-1 E_S')^-1 E_S W^-1 E_t' st and L' dx = Vt_S' dz_S + v st,
        # so that E_t dx = st (v'v - r'r) = st d2.
        d2, vv = _grow(Lm, m, Vt, v, r)
        for a in range(m):
            key[a] = r[a]
        _backward(Lm, m, key)  # key[:m] = (E_S W^-1 E_S')^-1 E_S W^-1 E_t'
        full = np.inf  # the step to the target's bound
        if d2 > _DEPENDENT * vv:
            full = max((bt - et) * st / d2, 0.0)
        part = np.inf  # the step to the first saturated multiplier reaching 0
        block = -1
        for a in range(m):
            da = -key[a] * st
            if sign[a] * da < 0.0:
                t = max(-zS[a] / da, 0.0)
                if t < part:
                    part = t
                    block = a
        if block < 0 and full == np.inf:
            break  # nothing moves the target's row to its bound
        t = min(full, part)
        moved = True
        stale = True
        ts = t * st
        for a in range(m):
            zS[a] -= ts * key[a]
            ka = ts * key[a]
            for j in range(n):
                xt[j] -= ka * Vt[a, j]
        for j in range(n):
            xt[j] += ts * v[j]
        zt += ts
        et += ts * d2
        if full <= part:  # the target joins S
            zS[m] = zt
            lo = l[target]
            ho = h[target]
            m = _join(Lm, m, Vt, v, r, d2, rows, member, bound, sign, target, lo, ho, st)
            target = -1
        else:  # the blocking row leaves S, the move goes on
            m = _drop(Lm, m, block, Vt, rows, bound, sign, zS, member)
    for i in range(p):
        zs[i] = 0.0
    for a in range(m):
        zs[rows[a]] = zS[a]
    if target >= 0:
        zs[target] = zt
    # (the moves' multipliers: the final piece is solved afresh by _refresh only when they
    # fail the verdict, which on ill-conditioned QPs their accumulated rounding can)
    return it, m if code == 0 and moved else -1


@_inner
def _refresh(E, Lw, m, fw, iw, zs):  # pragma: no cover - compiled
    """``zs`` (p): the equilibrium of the final piece of ``_active_set`` (its ``m``
    saturated rows, left in the work space ``fw``, ``iw``) solved afresh."""
    p, n = E.shape
    n1 = n + 1
    at = n1 * n1 + n1 * n
    x = fw[at + 3 * n1 + 2 * n : at + 3 * n1 + 3 * n]
    _piece(
        E,
        n,
        p,
        Lw,
        fw[: n1 * n1].reshape((n1, n1)),
        m,
        fw[n1 * n1 : at].reshape((n1, n)),
        fw[at : at + n1],
        fw[at + 3 * n1 + n : at + 3 * n1 + 2 * n],
        fw[at + n1 : at + 2 * n1],
        fw[at + 3 * n1 + 3 * n : at + 3 * n1 + 4 * n],
        x,
        fw[at + 3 * n1 + 4 * n + p : at + 3 * n1 + 4 * n + 2 * p],
    )
    zS = fw[at + n1 : at + 2 * n1]
    for i in range(p):
        zs[i] = 0.0
    for a in range(m):
        zs[iw[a]] = zS[a]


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
    array of the scaled iterations is allocated on its own: carving them from one block
    compiled 1.1 s slower (of about 6) and ran no faster; the start's arrays and the
    active-set phase's 20, which every QP with active rows needs, are carved from one float
    and one int block made once per call (allocations were a measurable part of small
    solves).

    Before anything is scaled, the start itself is judged by the verdict (``x = W^-1 (E' z0
    - c)``): a warm start whose active set is still right is returned after a Cholesky of
    ``W`` and a few products, with 0 iterations. Then the active-set phase
    (``_active_set``), whose answer goes through the same verdict; the scaled iterations
    below only when it fails, from where the phase ended.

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
    # What every QP's start and the active-set phase need, once per call, carved from one
    # float and one int block (an allocation costs about as much as a small QP's row
    # products); the iterations make their own when a QP needs them.
    floats, ints = _workspace(n, p)
    block = np.empty(n * n + 3 * n + 3 * p + floats)
    iw = np.empty(ints, np.int64)
    Lw = block[: n * n].reshape((n, n))
    at = n * n
    x = block[at : at + n]
    w = block[at + n : at + 2 * n]
    u = block[at + 2 * n : at + 3 * n]
    at += 3 * n
    z0 = block[at : at + p]
    evs = block[at + p : at + 2 * p]
    zs = block[at + 2 * p : at + 3 * p]
    fw = block[at + 3 * p :]  # the active-set phase's
    for q_index in range(count):
        packed = data[q_index * size : (q_index + 1) * size]  # W[i, j] at i n + j
        c = packed[o_c:o_E]
        E = packed[o_E:o_l].reshape((p, n))  # (2-D views, once per QP: see _verdict)
        Wq = packed[:o_c].reshape((n, n))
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
                Lw[i, j] = Wq[i, j]
        if not _chol(Lw, n):
            for i in range(n + p):
                row[i] = np.nan
            row[n + p] = 0
            row[n + p + 1] = _NOT_CONVEX
            row[n + p + 2] = np.inf  # (never within a threshold)
            for i in range(n + p + 3, n + p + 7):
                row[i] = np.nan
            continue
        # One verdict for every answer: the start, then the active-set phase, then the
        # iterations, each tried only when the one before fails it. Each gives the
        # multipliers zs; the answer is the network's output there, x = W^-1 (E' zs - c).
        # (The verdict is written out here, not called: numba compiles a compiled callee on
        # its own and again inside its caller.)
        it = 0
        code = _SOLVED
        for i in range(p):
            zs[i] = z0[i]
        stage = 0
        final = -1  # the active-set phase's saturated rows, when its answer may be refreshed
        tighten = 1.0  # of the iterations' own test (see below)
        My = q = s = zs  # (the iterations' own arrays, made in their set-up: read only after it)
        while True:
            for j in range(n):
                x[j] = -c[j]
            for i in range(p):
                zi = zs[i]
                if zi != 0.0:  # (most rows are inactive: a zero changes no entry)
                    for j in range(n):
                        x[j] += E[i, j] * zi
            _forward(Lw, n, x)
            _backward(Lw, n, x)
            for i in range(n):
                row[i] = x[i]
            for i in range(p):
                row[n + i] = zs[i]
            res, ev_norm, primal, dual = _verdict(Wq, c, E, lo, ho, x, zs, evs, u)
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
                # The active-set phase, from the start: the network's equilibrium found
                # piece by piece (_active_set); its answer goes through the verdict above.
                stage = 1
                cap = min(max_iter, _PHASE_CAP * (p + n))
                it, final = _active_set(E, lo, ho, c, Lw, z0, evs, zs, atol, rtol, cap, fw, iw)
                continue
            if stage == 1 and final >= 0:  # its final piece solved afresh, the same iteration
                _refresh(E, Lw, final, fw, iw, zs)
                final = -1
                continue
            if it >= max_iter:
                row[n + p + 1] = _MAX_ITER
                break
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
                        Ct[i, j] = E[j, i]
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
                    y[i] = zs[i] / s[i]  # (from where the active-set phase ended)
                x_free = 0.0  # ||W^-1 c||_W
                for i in range(n):
                    x_free += cb[i] * cb[i]
                x_free = np.sqrt(x_free)
                sigma = 0.95 * (1.0 - _LMAX) / 2.0

                mu = min(max(1.0 / dt0, _MU_MIN), _MU_MAX)  # dt0: the first implicit step, 1/mu
                last_certificate = False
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
