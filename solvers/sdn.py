"""The simplified dual neural network (Liu & Wang, IEEE TNN 17(6), 2006; paper §III.B).

The network has one neuron per row of ``E``::

    state:   eps dz/dt = F(z) = -E v + g(E v - z)
    output:  v = W^{-1} (E' z - c)
    g(w)_i = clip(w_i, l_i, h_i)

and is globally convergent to the optimum of any strictly convex QP; its equilibrium ``z*`` is
the QP's dual solution in the SDN convention (``W v + c = E' z``, ``z_i >= 0`` on a row at its
lower bound, ``<= 0`` at its upper bound). Solving a QP means finding an equilibrium of this
ODE. With ``M = E W^-1 E'`` and ``q = E W^-1 c``, ``E v = M z - q`` and ``z + F(z)`` is the
forward-backward (projected-gradient, unit step) map of the dual problem
``min 1/2 z'Mz - q'z + sigma(z)``; its fixed points are the network's equilibria.

Two ways of computing the equilibrium (time in units of ``eps``):

``method="implicit"`` (default)
    Accelerated fixed-point iteration of the network's forward-Euler map (PANOC-type, Stella,
    Themelis, Sopasakis & Patrinos 2017), in row-scaled coordinates. The rows are scaled
    (Jacobi, then a common factor) so that ``lambda_max(M) <= 0.9``; then the unit forward
    Euler step ``z + F(z)`` strictly decreases the forward-backward envelope ``phi(z)`` (a
    Lyapunov function of the network, minimised exactly at its equilibria). Each iteration
    computes a *linearly implicit Euler step* of the network with step ``dt = 1/mu``: ``F``
    is piecewise linear, and within one activation pattern (saturated rows ``S``, linear rows
    ``D``) the step solves ``(mu I - J) d = F`` with ``J = -[M_S: ; I_D:]``, i.e. ``d_D =
    -z_D/(1 + mu)`` and ``(M_SS + mu I) d_S = F_S - M_SD d_D`` (one Cholesky of ``|S| x |S|``).
    For ``mu -> 0`` this step lands exactly on the equilibrium of that linear piece. The
    pattern used for this step is read off ``E v - rho z`` with a small ``rho`` (1e-3 in scaled
    units: a row is dropped when its multiplier has the wrong sign rather than flipped to the
    other bound; ``rho`` only changes which piece is tried, not the equilibrium). The iterate
    moves to ``z + (1 - tau) F(z) + tau d`` with the largest ``tau`` in ``{1, 1/2, ..., 2^-11}``
    that decreases ``phi`` by ``sigma ||F||^2``, else takes the plain Euler step (``tau = 0``),
    which always does: globally convergent for every feasible QP. ``mu`` adapts: divided by
    100 after a full implicit step, multiplied by 10 otherwise (clipped to [1e-12, 1]). A
    warm start that already has the right activation pattern converges in one step. The loop
    is compiled with numba when it is installed.
``method="euler"``
    Plain forward-Euler steps ``z += dt F(z)`` with ``dt = 1 / (1 + lambda_max(M))``, the
    textbook simulation. Slow and, on ill-conditioned QPs, often short of the tolerance within
    ``max_iter``: it is kept for comparison, and says so in its status.

Stopping test (both methods), always in the original (unscaled) units: ``residual =
||F(z)||_inf = ||E v - g(E v - z)||_inf``, which is zero exactly at the optimum (it measures
the bound violation on saturated rows and the multiplier of rows that should be inactive). The
network has converged when ``residual <= atol + rtol * max(1, ||E v||_inf)``; the returned
residual is recomputed from the returned ``z`` (with ``E v = E x``), ``converged`` is never
True otherwise, and ``status`` is then ``"max_iter"`` (or, ``implicit`` only, ``"stalled"``
when no step changes ``z`` any more, or ``"primal_infeasible"``).

Infeasible constraints leave the network without an equilibrium (the envelope is unbounded
below and ``z`` diverges). ``implicit`` reports ``"primal_infeasible"`` when the last step
``dz`` is a Farkas direction to working precision: ``kappa = l'dz+ - h'dz- > 0`` and
``kappa / ||E'dz||_{W^-1} > 1e6 (1 + ||W^-1 c||_W + ||x||_W)`` (so no feasible point exists
with ``||x||_W`` below that bound); otherwise it stops at ``max_iter``. Never ``"solved"``.

Supports: warm start (from a previous ``z``), equality rows (``l == h``), one-sided and
infinite bounds, ``p = 0``. Needs ``W`` symmetric positive definite (status
``"not_strictly_convex"`` otherwise).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from .base import Solver, WarmStart
from .problem import QP, Result

try:
    from numba import njit as _numba_njit

    def _njit(fn):
        return _numba_njit(cache=True)(fn)

except ImportError:  # pragma: no cover - numba is optional; pure Python is slow but correct

    def _njit(fn):
        return fn


METHODS = ("implicit", "euler")

_LMAX = 0.9  # lambda_max of the scaled M is at most this
_RHO = 1e-3  # weight of z in the activation pattern of the implicit step (scaled units)
_MU_MIN, _MU_MAX = 1e-12, 1.0
_LINE_SEARCH = 12
_INFEASIBLE_RATIO = 1e6

# status codes of the compiled loop
_SOLVED, _MAX_ITER, _NOT_CONVEX, _INFEASIBLE, _STALLED = range(5)
_STATUS = {
    _SOLVED: "solved",
    _MAX_ITER: "max_iter",
    _NOT_CONVEX: "not_strictly_convex",
    _INFEASIBLE: "primal_infeasible",
    _STALLED: "stalled",
}


def _check_options(atol: object, rtol: object, max_iter: object, dt0: object) -> None:
    """Refuse options of the wrong type or range here, as the solver will take them, rather
    than at a first solve (``atol: true`` would be 1.0, ``max_iter: 2.5`` would be 2).

    Raises
    ------
    TypeError
        A tolerance or ``dt0`` that is not a real number, a ``max_iter`` that is not an
        integer (booleans are neither).
    ValueError
        A negative or non-finite tolerance, both tolerances zero (nothing would converge),
        ``max_iter`` below 1, or ``dt0`` not a positive finite number.
    """
    for name, value in (("atol", atol), ("rtol", rtol), ("dt0", dt0)):
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise TypeError(f"{name} must be a number (found {value!r})")
        if not np.isfinite(value) or value < 0 or (name == "dt0" and value == 0):
            bound = "> 0" if name == "dt0" else ">= 0"
            raise ValueError(f"{name} must be a finite number {bound} (found {value!r})")
    if atol == 0 and rtol == 0:
        raise ValueError("atol and rtol are both 0: no residual would ever pass; set one > 0")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int | np.integer):
        raise TypeError(f"max_iter must be a whole number (found {max_iter!r})")
    if max_iter < 1:
        raise ValueError(f"max_iter must be at least 1 (found {max_iter!r})")


class SDNSolver(Solver):
    """Simplified dual network driven to its equilibrium.

    Parameters
    ----------
    method : {"implicit", "euler"}
        How the equilibrium is computed (see module docstring).
    atol, rtol : float
        Absolute and relative tolerance on the equilibrium residual.
    max_iter : int, optional
        Steps before giving up; 500 for ``implicit``, 100000 for ``euler``.
    dt0 : float
        ``implicit`` only: first linearly implicit step size ``1/mu`` (scaled time units).
    """

    name = "sdn"
    supports_warm_start = True

    def __init__(
        self,
        method: str = "implicit",
        atol: float = 1e-9,
        rtol: float = 1e-9,
        max_iter: int | None = None,
        dt0: float = 1e8,
    ) -> None:
        if not isinstance(method, str) or method not in METHODS:
            raise ValueError(f"unknown SDN method {method!r}; choose one of {', '.join(METHODS)}")
        if max_iter is None:
            max_iter = 500 if method == "implicit" else 100_000
        _check_options(atol, rtol, max_iter, dt0)
        super().__init__(method=method, atol=atol, rtol=rtol, max_iter=max_iter, dt0=dt0)
        self.method = method
        self.atol = float(atol)
        self.rtol = float(rtol)
        self.max_iter = int(max_iter)
        self.dt0 = float(dt0)
        if method == "implicit":
            compile_kernel()

    @property
    def compile_time(self) -> float:
        """Seconds this process spent compiling (or loading) the numba kernel, once."""
        return _COMPILE_TIME[0]

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        if warm_start is None:
            z0 = np.zeros(qp.p)
        else:
            z0 = np.ascontiguousarray(warm_start.z, dtype=float)
        if self.method == "implicit":
            mu0 = min(max(1.0 / self.dt0, _MU_MIN), _MU_MAX)
            x, z, iterations, code = _implicit(
                *(np.ascontiguousarray(a) for a in (qp.W, qp.c, qp.E, qp.l, qp.h, z0)),
                self.atol,
                self.rtol,
                self.max_iter,
                mu0,
            )
            if code == _NOT_CONVEX:
                return _failed(qp, "not_strictly_convex")
        else:
            try:
                factor = scipy.linalg.cho_factor(qp.W, lower=True, check_finite=False)
            except np.linalg.LinAlgError:
                return _failed(qp, "not_strictly_convex")
            W_inv_Et = scipy.linalg.cho_solve(factor, qp.E.T, check_finite=False)  # (n, p)
            W_inv_c = scipy.linalg.cho_solve(factor, qp.c, check_finite=False)  # (n,)
            network = _Network(qp, qp.E @ W_inv_Et, qp.E @ W_inv_c)
            z, iterations = self._integrate_euler(network, z0)
            x = W_inv_Et @ z - W_inv_c
            code = _MAX_ITER
        # The verdict, always recomputed from the returned point in the original units.
        verdict = _verdict(qp.W, qp.c, qp.E, qp.l, qp.h, x, z)
        return self._result(x, z, int(iterations), int(code), *verdict)

    def _result(
        self,
        x: np.ndarray,
        z: np.ndarray,
        iterations: int,
        code: int,
        residual: float,
        ev_norm: float,
        primal: float,
        dual: float,
    ) -> Result:
        threshold = self.atol + self.rtol * max(1.0, ev_norm)  # == self.tolerance(E x, z)
        converged = bool(residual <= threshold)
        if converged:
            status = "solved"
        else:
            status = _STATUS[code] if code != _SOLVED else "max_iter"
        return Result(
            x=x,
            z=z,
            converged=converged,
            status=status,
            iterations=iterations,
            residual=float(residual),
            solve_time=0.0,
            info={
                "method": self.method,
                "tolerance": threshold,
                "primal_residual": float(primal),  # == problem.primal_residual(qp, x)
                "dual_residual": float(dual),  # == problem.dual_residual(qp, x, z)
            },
        )

    def solve_batch(
        self, qps: Sequence[QP], warm_starts: Sequence[WarmStart | None] | None = None
    ) -> list[Result]:
        """Solve many QPs of one shape in one compiled call (``implicit`` only).

        The robots of one control step have QPs of equal shapes; solving them together
        removes the per-call Python overhead that dominates small QPs. Each QP is the same
        network simulated exactly as by ``solve``, with the same stopping test, so results
        equal ``[solve(qp, ws) for ...]`` to the last bit. QPs of different shapes, or the
        ``euler`` method, are solved one by one.

        Returns one ``Result`` per QP; each ``solve_time`` is the batch's wall time divided
        by the number of QPs (seconds).
        """
        if warm_starts is None:
            warm_starts = [None] * len(qps)
        shapes = {(qp.n, qp.p) for qp in qps}
        if self.method != "implicit" or len(shapes) != 1 or not qps:
            return [self.solve(qp, ws) for qp, ws in zip(qps, warm_starts, strict=True)]
        start = time.perf_counter()
        (n, p) = shapes.pop()
        z0 = np.zeros((len(qps), p))
        for i, ws in enumerate(warm_starts):
            if ws is not None and np.shape(ws.z) == (p,) and np.all(np.isfinite(ws.z)):
                z0[i] = ws.z
        return self.solve_stacked(
            np.stack([qp.W for qp in qps]),
            np.stack([qp.c for qp in qps]),
            np.stack([qp.E for qp in qps]).reshape(len(qps), p, n),
            np.stack([qp.l for qp in qps]).reshape(len(qps), p),
            np.stack([qp.h for qp in qps]).reshape(len(qps), p),
            z0,
            start,
        )

    def solve_stacked(
        self,
        W: np.ndarray,
        c: np.ndarray,
        E: np.ndarray,
        l: np.ndarray,
        h: np.ndarray,
        z0: np.ndarray,
        start: float | None = None,
    ) -> list[Result]:
        """``solve_batch`` of QPs already stacked along a leading axis (``implicit`` only).

        Parameters
        ----------
        W, c, E, l, h : ndarray
            Shapes (B, n, n), (B, n), (B, p, n), (B, p), (B, p), C-contiguous floats, each
            slice a valid ``QP`` (not checked here).
        z0 : ndarray, shape (B, p)
            Finite warm starts of the multipliers (zeros for a cold start).
        start : float, optional
            ``time.perf_counter()`` the solve times count from; now by default.
        """
        if start is None:
            start = time.perf_counter()
        mu0 = min(max(1.0 / self.dt0, _MU_MIN), _MU_MAX)
        X, Z, its, codes, verdicts = _implicit_batch(
            W, c, E, l, h, z0, self.atol, self.rtol, self.max_iter, mu0
        )
        results = []
        for i, (it, code, verdict) in enumerate(
            zip(its.tolist(), codes.tolist(), verdicts.tolist(), strict=True)
        ):
            if code == _NOT_CONVEX:
                results.append(_failed_shape(c.shape[1], l.shape[1], "not_strictly_convex"))
            else:
                results.append(self._result(X[i], Z[i], it, code, *verdict))
        elapsed = (time.perf_counter() - start) / max(len(results), 1)
        for result in results:
            result.solve_time = elapsed
        return results

    def tolerance(self, Ev: np.ndarray, z: np.ndarray) -> float:
        """Residual threshold at a point with row values ``Ev`` (p,) and state ``z`` (p,)."""
        return self.atol + self.rtol * max(1.0, _norm(Ev))

    def _integrate_euler(self, net: _Network, z: np.ndarray) -> tuple[np.ndarray, int]:
        if net.p == 0:
            return z, 0
        dt = 1.0 / (1.0 + float(np.linalg.eigvalsh(net.M)[-1]))
        for iteration in range(self.max_iter):
            F, Ev, _ = net.rhs(z)
            if _norm(F) <= self.tolerance(Ev, z):
                return z, iteration
            z = z + dt * F
        return z, self.max_iter


class _Network:
    """The network's right-hand side for one QP, with ``M = E W^-1 E'`` and ``q = E W^-1 c``."""

    def __init__(self, qp: QP, M: np.ndarray, q: np.ndarray) -> None:
        self.M = 0.5 * (M + M.T)
        self.q = q
        self.l = qp.l
        self.h = qp.h
        self.p = qp.p

    def rhs(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``F(z)``, ``E v`` and ``E v - z``, each shape (p,)."""
        Ev = self.M @ z - self.q
        w = Ev - z
        return np.clip(w, self.l, self.h) - Ev, Ev, w


_COMPILE_TIME = [0.0]
_COMPILED = [False]


def compile_kernel() -> float:
    """Compile (or load from numba's cache) the ``implicit`` kernel; seconds it took.

    Called when the first ``SDNSolver`` is made, so that compilation is never inside a
    solve's timer; later calls return the time of the first.
    """
    if not _COMPILED[0]:
        _COMPILED[0] = True  # before the solver below is made: it calls this function
        start = time.perf_counter()
        qp = QP(W=np.eye(2), c=np.ones(2), E=np.eye(2), l=[0.0, -np.inf], h=[1.0, np.inf])
        solver = SDNSolver()
        solver._solve(qp, solver._solve(qp, None))  # every compiled path a solve takes
        solver.solve_batch([qp, qp])
        _COMPILE_TIME[0] = time.perf_counter() - start
    return _COMPILE_TIME[0]


def _norm(a: np.ndarray) -> float:
    return float(np.max(np.abs(a), initial=0.0))


def _failed(qp: QP, status: str) -> Result:
    return _failed_shape(qp.n, qp.p, status)


def _failed_shape(n: int, p: int, status: str) -> Result:
    return Result(np.full(n, np.nan), np.full(p, np.nan), False, status, 0, float("inf"), 0.0)


# ---------------------------------------------------------------------------------------------
# The compiled loop of method "implicit". Small dense linear algebra written out so that numba
# compiles it without LAPACK call overhead; every function also runs as plain Python.


@_njit
def _verdict(W, c, E, lo, ho, x, z):  # pragma: no cover - compiled
    """``||E x - clip(E x - z, l, h)||_inf``, ``||E x||_inf``, primal and dual residuals."""
    res = 0.0
    ev_norm = 0.0
    primal = 0.0
    for i in range(E.shape[0]):
        ev = 0.0
        for j in range(x.size):
            ev += E[i, j] * x[j]
        res = max(res, abs(ev - min(max(ev - z[i], lo[i]), ho[i])))
        ev_norm = max(ev_norm, abs(ev))
        primal = max(primal, lo[i] - ev, ev - ho[i])
    dual = 0.0
    for j in range(x.size):
        t = c[j]
        for k in range(x.size):
            t += W[j, k] * x[k]
        for i in range(E.shape[0]):
            t -= E[i, j] * z[i]
        dual = max(dual, abs(t))
    return res, ev_norm, primal, dual


@_njit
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


@_njit
def _forward(L, m, b):  # pragma: no cover - compiled
    for i in range(m):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * b[k]
        b[i] = t / L[i, i]


@_njit
def _backward(L, m, b):  # pragma: no cover - compiled
    for i in range(m - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, m):
            t -= L[k, i] * b[k]
        b[i] = t / L[i, i]


@_njit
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


@_njit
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


@_njit
def _implicit(W, c, E, lo, ho, z0, atol, rtol, max_iter, mu0):  # pragma: no cover - compiled
    """Returns ``(x, z, iterations, status code)``."""
    n = c.size
    p = E.shape[0]
    Lw = W.copy()
    if not _chol(Lw, n):
        return np.zeros(n), z0.copy(), 0, _NOT_CONVEX
    # B = L^-1 E', M = B'B = E W^-1 E', q = B'L^-1 c, x = L^-T (B z - L^-1 c)
    B = np.empty((n, p))
    col = np.empty(n)
    for j in range(p):
        for i in range(n):
            col[i] = E[j, i]
        _forward(Lw, n, col)
        for i in range(n):
            B[i, j] = col[i]
    cb = c.copy()
    _forward(Lw, n, cb)
    if p == 0:
        x = -cb
        _backward(Lw, n, x)
        return x, z0.copy(), 0, _SOLVED
    M = B.T @ B
    q = B.T @ cb
    # Row scaling s: unit diagonal, then lambda_max <= min(||.||_F, max row sum) <= _LMAX.
    s = np.ones(p)
    for i in range(p):
        if M[i, i] > 1e-300:
            s[i] = 1.0 / np.sqrt(M[i, i])
    frob = 0.0
    rowsum = 0.0
    for i in range(p):
        r = 0.0
        for j in range(p):
            v = s[i] * M[i, j] * s[j]
            frob += v * v
            r += abs(v)
        rowsum = max(rowsum, r)
    factor = np.sqrt(_LMAX / max(min(np.sqrt(frob), rowsum), 1e-300))
    for i in range(p):
        s[i] *= factor
    for i in range(p):
        for j in range(p):
            M[i, j] *= s[i] * s[j]
    q = q * s
    l = lo * s
    h = ho * s
    y = z0 / s
    x_free = np.sqrt(cb @ cb)  # ||W^-1 c||_W
    sigma = 0.95 * (1.0 - _LMAX) / 2.0

    A = np.empty((p, p))
    idx = np.empty(p, np.int64)
    sat = np.zeros(p, np.bool_)
    F = np.empty(p)
    d = np.empty(p)
    rhs = np.empty(p)
    mu = mu0
    last_certificate = False
    code = _MAX_ITER
    it = 0
    while it < max_iter:
        My = M @ y
        if _converged(y, My, q, s, lo, ho, atol, rtol):
            code = _SOLVED
            break
        it += 1
        m = 0
        for i in range(p):
            ev = My[i] - q[i]
            F[i] = min(max(ev - y[i], l[i]), h[i]) - ev
            wr = ev - _RHO * y[i]
            sat[i] = not (l[i] < wr < h[i])
            if sat[i]:
                idx[m] = i
                m += 1
        phi, ff = _envelope(y, My, q, l, h)
        # Linearly implicit Euler step (dt = 1/mu) on the piece with pattern `sat`.
        while True:
            for i in range(p):
                d[i] = 0.0 if sat[i] else -y[i] / (1.0 + mu)
            for a in range(m):
                ia = idx[a]
                ev = My[ia] - q[ia]
                t = min(max(ev - _RHO * y[ia], l[ia]), h[ia]) - ev
                for j in range(p):
                    if not sat[j]:
                        t -= M[ia, j] * d[j]
                rhs[a] = t
                for b in range(a + 1):
                    A[a, b] = M[ia, idx[b]]
                A[a, a] += mu
            if _chol(A, m):
                break
            mu = min(mu * 100.0, 1e300)
        _forward(A, m, rhs)
        _backward(A, m, rhs)
        for a in range(m):
            d[idx[a]] = rhs[a]
        MF = M @ F
        Md = M @ d
        # Mix with the Euler step until the envelope decreases enough (tau = 0 always does).
        tau = 1.0
        accepted = False
        slack = 1e-13 * max(1.0, abs(phi))
        y_new = y + F
        for ls in range(_LINE_SEARCH):
            y_try = y + (1.0 - tau) * F + tau * d
            My_try = My + (1.0 - tau) * MF + tau * Md
            if ls == 0 and _converged(y_try, My_try, q, s, lo, ho, atol, rtol):
                accepted = True
            else:
                phi_try, _ = _envelope(y_try, My_try, q, l, h)
                accepted = phi_try <= phi - sigma * ff + slack
            if accepted:
                y_new = y_try
                break
            tau *= 0.5
        if not accepted:
            tau = 0.0
        step = y_new - y
        y = y_new
        if tau == 1.0:
            mu = max(mu * 0.01, _MU_MIN)
        else:
            mu = min(mu * 10.0, _MU_MAX)
        # Stalled, or a Farkas certificate of infeasibility (in the original units)?
        big = 0.0
        for i in range(p):
            big = max(big, abs(step[i]))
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
                Etu = B @ (s * step / big)  # W^-1/2 E' dz, without cancellation
                xk = B @ (s * y) - cb
                bound = _INFEASIBLE_RATIO * (1.0 + x_free + np.sqrt(xk @ xk))
                certificate = kappa > bound * np.sqrt(Etu @ Etu)
            if certificate and last_certificate:  # two steps in a row
                code = _INFEASIBLE
                break
            last_certificate = certificate
    z = s * y
    x = B @ z - cb
    _backward(Lw, n, x)
    return x, z, it, code


@_njit
def _implicit_batch(W, c, E, lo, ho, z0, atol, rtol, max_iter, mu0):  # pragma: no cover
    """``_implicit`` and ``_verdict`` for each of B stacked QPs (leading axis)."""
    count, n = c.shape
    p = E.shape[1]
    X = np.empty((count, n))
    Z = np.empty((count, p))
    its = np.zeros(count, dtype=np.int64)
    codes = np.zeros(count, dtype=np.int64)
    verdicts = np.zeros((count, 4))
    for b in range(count):
        x, z, it, code = _implicit(
            W[b], c[b], E[b], lo[b], ho[b], z0[b].copy(), atol, rtol, max_iter, mu0
        )
        X[b] = x
        Z[b] = z
        its[b] = it
        codes[b] = code
        res, ev_norm, primal, dual = _verdict(W[b], c[b], E[b], lo[b], ho[b], x, z)
        verdicts[b, 0] = res
        verdicts[b, 1] = ev_norm
        verdicts[b, 2] = primal
        verdicts[b, 3] = dual
    return X, Z, its, codes, verdicts
