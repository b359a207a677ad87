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
    100 after a full implicit step, multiplied by 10 otherwise (clipped to [1e-12, 1]).

    Before these iterations the start itself is judged: the warm start's ``z`` (or zero),
    returned with 0 iterations when the verdict below passes for it. Then the **active-set
    phase** computes the equilibrium piece by piece. Within one activation pattern (the
    saturated rows ``S`` at their bounds, the others linear) the network is linear and its
    equilibrium solves one linear system, ``z_S = (E_S W^-1 E_S')^-1 (bound_S + E_S W^-1
    c)``, ``z_D = 0`` (the linearly implicit step above with ``mu = 0``: it lands on that
    piece's equilibrium). The phase starts on the start's piece (the rows with a multiplier
    beyond the threshold, or for a cold start the rows the unconstrained optimum breaks, if
    at most two; else none), releases every saturated row whose multiplier has the wrong
    sign and lands on the smaller piece's equilibrium, until every sign is right; then it
    takes the row outside ``S`` that the output breaks most (relative to its row's norm),
    moves the multipliers along the piece towards that row's bound (the row's multiplier
    grows, ``S`` stays at its bounds) and stops at the first change of pattern: the row's
    bound (the equilibrium of the piece with that row saturated) or a saturated row's
    multiplier reaching zero (that row is released; the move goes on). Every change of
    pattern is one iteration. This is the dual active-set method (Goldfarb & Idnani 1983;
    DAQP's order of rows), here on the network's own pieces: each move keeps the network's
    multipliers sign-right and does not lower its dual objective (it raises it on every move
    of nonzero length), so, but for ties, no pattern repeats and it ends at the equilibrium
    after finitely many changes. The Cholesky factor of ``E_S W^-1
    E_S'`` is grown by one row when a row is saturated and shrunk by Givens rotations when
    one is released (no refactoring); a row that depends on the saturated ones is not
    saturated. Its answer goes through the same verdict. When the phase gives up (at ``4
    (p + n)`` iterations, or when no multiplier can move a broken row's value: infeasible
    or degenerate beyond it) or its answer fails the verdict, the accelerated iterations
    go on from where it ended, within the same ``max_iter``. All of it is one call
    compiled with numba when it is installed.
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

``implicit`` tests its iterations on their own ``E v = (M y - q) / s`` (scaled units), and the
returned point on ``E x`` recomputed from ``x``: the same numbers computed two ways, which
differ by rounding, by much on an ill-conditioned ``W`` (1e-9 at cond(W) = 1e9). Since the
residual moves by at most twice that difference, the returned point of iterations whose own
test passed is held to the threshold plus a **rounding allowance** of ``(2 + rtol)
||E v - E x||_inf``: no tighter than the arithmetic can resolve, and at most 1000 times the
threshold (a QP whose arithmetic cannot resolve that is not solved). ``info`` reports the
allowance (0.0 for a start or an active-set answer that passed, and on well-conditioned QPs about
1e-16), and ``info["tolerance"]`` includes it. A returned point that fails even so sends
the iterations on with their own test ten times tighter, at most twice, within
``max_iter``; then the status is ``"stalled"``.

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

import math
import sys
import threading
import time
from collections.abc import Sequence
from types import ModuleType

import numpy as np

from .base import Solver, WarmStart
from .problem import QP, Result, ResultBatch, block_of, stacked_block

METHODS = ("implicit", "euler")

MAX_ITER = 10**9
"""Largest ``max_iter``: the compiled kernels count iterations in 64-bit integers, and a
billion network steps of one QP already take hours."""


def _check_options(
    method: object, atol: object, rtol: object, max_iter: object, dt0: object
) -> None:
    """Refuse options of the wrong type or range here, as the solver will take them, rather
    than at a first solve (``atol: true`` would be 1.0, ``max_iter: 2.5`` would be 2). Every
    bad option is reported at once, joined by ``; ``.

    Raises
    ------
    TypeError
        Only options of the wrong type: a tolerance or ``dt0`` that is not a real number, a
        ``max_iter`` that is not an integer (booleans are neither).
    ValueError
        An unknown ``method``, a negative or non-finite tolerance, both tolerances zero
        (nothing would converge), ``max_iter`` below 1, or ``dt0`` not a positive finite
        number (with the type errors, if any).
    """
    key = _options_key(method, atol, rtol, max_iter, dt0)
    if key is not None and key in _CHECKED_OPTIONS:  # (a fleet's 10,000 solvers: once)
        return
    problems: list[tuple[type[Exception], str]] = []  # in the order of the parameters
    if not isinstance(method, str) or method not in METHODS:
        problems.append(
            (ValueError, f"unknown SDN method {method!r} (choose one of {', '.join(METHODS)})")
        )
    for name, value in (("atol", atol), ("rtol", rtol), ("max_iter", max_iter), ("dt0", dt0)):
        problem = _option_problem(name, value)
        if problem is not None:
            problems.append(problem)
    if atol == 0 and rtol == 0:
        message = "atol and rtol are both 0: no residual would ever pass; set one > 0"
        problems.append((ValueError, message))
    if problems:
        kinds = {kind for kind, _ in problems}
        raise (TypeError if kinds == {TypeError} else ValueError)(
            "; ".join(message for _, message in problems)
        )
    if key is not None and len(_CHECKED_OPTIONS) < 64:
        _CHECKED_OPTIONS.add(key)


_CHECKED_OPTIONS: set[tuple] = set()
"""Options ``_check_options`` found good, as ``_options_key`` gives them."""


def _options_key(*options: object) -> tuple | None:
    """The options as a key of ``_CHECKED_OPTIONS``: each value with its exact type (so
    that ``True`` is not ``1``, nor ``1.0``), None when one is of a type of its own
    (another type's ``==`` and hash could call an option good that is not)."""
    if not all(type(v) in (str, int, float) for v in options):
        return None
    return tuple((type(v), v) for v in options)


def _option_problem(name: str, value: object) -> tuple[type[Exception], str] | None:
    """What is wrong with the SDN option ``name`` (a tolerance, ``max_iter`` or ``dt0``), as
    (the exception's type, the message), or None."""
    if name == "max_iter":
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            return TypeError, f"max_iter must be a whole number (found {value!r})"
        if value < 1:
            return ValueError, f"max_iter must be at least 1 (found {value!r})"
        if value > MAX_ITER:
            return ValueError, f"max_iter must be at most {MAX_ITER:,} (found {_shown(value)})"
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return TypeError, f"{name} must be a number (found {value!r})"
    try:
        number = float(value)
        found = repr(value)
    except OverflowError:  # a whole number beyond any float
        number, found = math.inf, _shown(value)
    if not math.isfinite(number) or number < 0 or (name == "dt0" and number == 0):
        bound = "> 0" if name == "dt0" else ">= 0"
        return ValueError, f"{name} must be a finite number {bound} (found {found})"
    return None


def _shown(value: int | np.integer) -> str:
    """A whole number as an option's message shows it: 3 significant digits, or its count
    of digits when no float holds it."""
    try:
        return f"{value:.3g}"
    except OverflowError:
        pass
    try:
        digits = f"{len(str(abs(int(value)))):,}"
    except ValueError:  # past Python's limit of digits for an int's string (the API's)
        digits = f"more than {sys.get_int_max_str_digits():,}"
    return f"a whole number of {digits} digits"


class SDNSolver(Solver):
    """Simplified dual network driven to its equilibrium.

    Parameters
    ----------
    method : {"implicit", "euler"}
        How the equilibrium is computed (see module docstring).
    atol, rtol : float
        Absolute and relative tolerance on the equilibrium residual.
    max_iter : int, optional
        Iterations before giving up (changes of pattern of the active-set phase and
        accelerated steps, together); 2000 for ``implicit`` (generated QPs of cond(W) up
        to 1e6, 40 variables and 120 rows need up to about 190; MPC QPs 0-40), 100000 for
        ``euler``.
    dt0 : float
        ``implicit`` only: first linearly implicit step size ``1/mu`` (scaled time units).
    """

    name = "sdn"
    supports_warm_start = True
    checks_options_when_made = True  # every option is converted (or rejected) in __init__
    solve_replaced_anywhere = False
    """Set once some instance's ``solve`` was replaced (``solver.solve = ...``, as tests do
    with ``monkeypatch``) and never reset: while it is False, a fleet of SDN solvers is
    known to be solved in one call without looking at each of its 10,000 instances."""

    def __setattr__(self, name: str, value: object) -> None:
        if name == "solve":
            SDNSolver.solve_replaced_anywhere = True
        super().__setattr__(name, value)

    def __init__(
        self,
        method: str = "implicit",
        atol: float = 1e-9,
        rtol: float = 1e-9,
        max_iter: int | None = None,
        dt0: float = 1e8,
    ) -> None:
        if max_iter is None:
            max_iter = 100_000 if method == "euler" else 2000
        _check_options(method, atol, rtol, max_iter, dt0)
        super().__init__(method=method, atol=atol, rtol=rtol, max_iter=max_iter, dt0=dt0)
        self.method = method
        self.atol = float(atol)
        self.rtol = float(rtol)
        self.max_iter = int(max_iter)
        self.dt0 = float(dt0)

    @property
    def compile_time(self) -> float:
        """Seconds this process spent compiling (or loading) the numba kernel, once."""
        return _COMPILE_TIME[0]

    def solve(self, qp: QP, warm_start: WarmStart | None = None) -> Result:
        """``Solver.solve`` (see there), in one compiled call for ``implicit``.

        The first ``implicit`` solve of a process compiles (or loads) the kernel before its
        timer starts. A warm start is used when its ``x`` and ``z`` have the QP's shapes and
        its ``z`` is finite (the kernel checks; only ``z`` enters the network). The timer
        holds everything else: the warm start's checks, the call and the result.
        """
        if self.method != "implicit":
            return super().solve(qp, warm_start)
        kernel = _SINGLE[0]
        if kernel is None:
            compile_kernel()
            kernel = _SINGLE[0]
        start = _clock()
        packed = qp._packed  # the QP's arrays in one flat block (QP(...) made it)
        c = qp.c
        l = qp.l
        if packed is None:  # a QP.trusted
            packed = block_of(qp.W, c, qp.E, l, qp.h)
        n = c.shape[0]
        p = l.shape[0]
        z0 = _NO_START
        if warm_start is not None:
            try:
                z_ws = warm_start.z
                x_ws = warm_start.x
            except AttributeError:
                z_ws = x_ws = None
            if type(z_ws) is _ARRAY and type(x_ws) is _ARRAY:  # (the usual case, quickly)
                if z_ws.shape == (p,) and x_ws.shape == (n,):
                    z0 = z_ws if z_ws.dtype is _FLOAT and z_ws.flags.c_contiguous else _c(z_ws)
            elif np.shape(z_ws) == (p,) and np.shape(x_ws) == (n,):
                z0 = _c(z_ws)
        out = np.empty(n + p + _TAIL)
        kernel(packed, n, p, z0, self.atol, self.rtol, self.max_iter, self.dt0, out)
        return _result(out, n, p, "implicit", start)

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        if self.method == "implicit":
            return self.solve(qp, warm_start)  # one compiled call, not the generic wrapper
        z0 = np.zeros(qp.p) if warm_start is None else np.array(warm_start.z, dtype=float)
        import scipy.linalg  # (the comparison method only)

        try:
            factor = scipy.linalg.cho_factor(qp.W, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return _failed(qp, "not_strictly_convex")
        W_inv_Et = scipy.linalg.cho_solve(factor, qp.E.T, check_finite=False)  # (n, p)
        W_inv_c = scipy.linalg.cho_solve(factor, qp.c, check_finite=False)  # (n,)
        network = _Network(qp, qp.E @ W_inv_Et, qp.E @ W_inv_c)
        z, iterations = self._integrate_euler(network, z0)
        x = W_inv_Et @ z - W_inv_c
        # The verdict, always recomputed from the returned point in the original units, by
        # the Python of the kernel's verdict (no compilation for this comparison method).
        _verdict = _kernel()._verdict  # (its Python: nothing is compiled for this method)
        res, ev_norm, primal, dual = getattr(_verdict, "py_func", _verdict)(
            qp.W, qp.c, qp.E, qp.l, qp.h, x, z, np.empty(qp.p), np.empty(qp.n)
        )
        threshold = self.atol + self.rtol * max(1.0, ev_norm)
        tail = np.array(
            [iterations, _kernel()._MAX_ITER, res, threshold, primal, dual, 0.0], dtype=float
        )
        return _result(np.concatenate([x, z, tail]), qp.n, qp.p, self.method, None)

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
        start = _clock()
        (n, p) = shapes.pop()
        z0 = np.zeros((len(qps), p))
        for i, ws in enumerate(warm_starts):
            if ws is not None and np.shape(ws.z) == (p,) and np.all(np.isfinite(ws.z)):
                z0[i] = ws.z
        data = np.concatenate(
            [block_of(q.W, q.c, q.E, q.l, q.h) if q._packed is None else q._packed for q in qps]
        )
        return list(self._run(data, n, p, z0.reshape(-1), start))

    def solve_stacked(
        self,
        W: np.ndarray,
        c: np.ndarray,
        E: np.ndarray,
        l: np.ndarray,
        h: np.ndarray,
        z0: np.ndarray,
        start: float | None = None,
    ) -> ResultBatch:
        """``solve_batch`` of QPs already stacked along a leading axis (``implicit`` only).

        Parameters
        ----------
        W, c, E, l, h : ndarray
            Shapes (B, n, n), (B, n), (B, p, n), (B, p), (B, p), each slice a valid ``QP``
            (not checked here); copied as float64 into one block, unless they are the views
            of one already (``problem.pack_stacked``), which is then read in place.
        z0 : ndarray, shape (B, p)
            Finite warm starts of the multipliers (zeros for a cold start), or empty for cold
            starts.

        Returns
        -------
        ResultBatch
            One ``Result`` per QP, made when read, and their fields as arrays (``x`` (B, n),
            ``z`` (B, p), ``converged``, ``iterations``, ``residual``, ``solve_time``).

        Raises
        ------
        ValueError
            ``z0`` neither empty nor of B p entries.
        """
        count, n = c.shape
        data = stacked_block(W, c, E, l, h)  # (the loop's QPs: already one block)
        if data is None:
            data = np.concatenate(
                (W.reshape(count, -1), c, E.reshape(count, -1), l, h), axis=1, dtype=float
            )
        return self.solve_packed(data, n, l.shape[1], z0, start)

    def solve_packed(
        self, block: np.ndarray, n: int, p: int, z0: np.ndarray, start: float | None = None
    ) -> ResultBatch:
        """``solve_stacked`` of QPs already packed into one block, read in place: the
        block that ``problem.pack_stacked`` made and whose views the caller filled (the
        loop's QPs), so that it need not be found again from the views.

        Parameters
        ----------
        block : ndarray, shape (B, n n + n + p n + 2 p)
            C-contiguous float64, each row one QP as ``problem.pack`` packs it (its values
            are not checked; its shape is: ValueError for a row of another length).
        n, p : int
            Variables and rows of every QP.
        z0, start
            As ``solve_stacked``.
        """
        width = n * n + n + p * n + 2 * p
        if block.ndim != 2 or block.shape[1] != width:
            # (the kernel would read the rows as QPs of another size, or as fewer of them)
            raise ValueError(
                f"block has shape {block.shape}; QPs of {n} variables and {p} rows are packed "
                f"as rows of {width} numbers (problem.pack_stacked)"
            )
        count = len(block)
        z0 = np.ascontiguousarray(z0, dtype=float).reshape(-1)
        if z0.size not in (0, count * p):
            # (the solvers import nothing of formcli's: formcli.errors.counted, inline)
            entries = "entry" if z0.size == 1 else "entries"
            qps, need = ("QP", "needs") if count == 1 else ("QPs", "need")
            raise ValueError(
                f"z0 has {z0.size} {entries}; {count} {qps} of {p} row{'' if p == 1 else 's'} "
                f"{need} {count * p}"
            )
        return self._run(block.reshape(-1), n, p, z0, start)

    def _run(
        self, data: np.ndarray, n: int, p: int, z0: np.ndarray, start: float | None
    ) -> ResultBatch:
        """The compiled call on B packed QPs ``data`` (B K,) (``problem.pack`` one after the
        other), warm starts ``z0`` (B p,); one ``Result`` per QP, each with the batch's time
        per QP."""
        if not _COMPILED[0]:
            compile_kernel()  # the first call of a process: before the timer starts
            start = None
        if start is None:
            start = _clock()
        count = data.size // (n * n + n + p * n + 2 * p)
        out = np.empty(count * (n + p + _TAIL))
        _implicit_batch(data, n, p, z0, self.atol, self.rtol, self.max_iter, self.dt0, out)
        results = _results(out.reshape(count, -1), n, p, "implicit")
        results.solve_time[:] = (_clock() - start) / max(count, 1)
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


class SDNResult(Result):
    """The SDN's ``Result``: the same fields, its ``info`` built when first read.

    ``info``: ``method``, ``tolerance`` (the residual's threshold, the rounding allowance
    included), ``rounding_allowance`` (see the module's stopping test; 0.0 but on
    ill-conditioned QPs), ``primal_residual`` (== ``problem.primal_residual(qp, x)``) and
    ``dual_residual`` (== ``problem.dual_residual(qp, x, z)``), all computed by the compiled
    call from the returned point.
    """

    @property
    def info(self) -> dict:
        info = self._info
        if info is None:
            threshold, primal, dual, allowance = self._row[-4:].tolist()
            info = self._info = {
                "method": self._method,
                "tolerance": threshold,
                "rounding_allowance": allowance,
                "primal_residual": primal,
                "dual_residual": dual,
            }
        return info

    @info.setter
    def info(self, value: dict) -> None:
        self._info = value


def _results(rows: np.ndarray, n: int, p: int, method: str) -> ResultBatch:
    """The results of every kernel output row (B, n + p + tail) as a ``ResultBatch``: the
    verdict read for all rows at once; a converged row's ``SDNResult`` made inline when it is
    read, every other row's by ``_result``."""
    at = n + p
    residual, threshold, dual = rows[:, at + 2], rows[:, at + 3], rows[:, at + 5]
    # (as _result: the residual within its finite threshold and a finite dual residual)
    solved = (residual <= threshold) & (threshold < math.inf) & (dual < math.inf)
    iterations = rows[:, at].astype(np.int64)

    def make(i: int) -> Result:
        row = rows[i]
        if not solved[i]:
            return _result(row, n, p, method, None)
        result = _new(SDNResult)  # (attributes set one by one, as _result sets them)
        result.x = row[:n]
        result.z = row[n:at]
        result.converged = True
        result.status = "solved"
        result.iterations = int(iterations[i])
        result.residual = float(residual[i])
        result._row = row
        result._method = method
        result._info = None
        result.solve_time = 0.0
        return result

    return ResultBatch(
        rows[:, :n], rows[:, n:at], solved, iterations, residual, np.zeros(len(rows)), make
    )


def _result(row: np.ndarray, n: int, p: int, method: str, start: float | None) -> Result:
    """The ``Result`` of one kernel output row: ``x`` (n), ``z`` (p), then iterations,
    status code, residual, its threshold, primal and dual residual (see
    ``_implicit_batch``). ``converged`` is the kernel's verdict: the residual recomputed
    from the returned point within the threshold. ``solve_time``: seconds since ``start``
    (``time.perf_counter``), 0 without one."""
    at = n + p
    residual = row.item(at + 2)
    # (the threshold, == SDNSolver.tolerance(E x, z), is infinite when E x overflowed, and a
    # non-finite dual residual means x did: neither is an answer)
    if residual <= row.item(at + 3) < math.inf and row.item(at + 5) < math.inf:
        converged = True
        status = "solved"
    else:
        converged = False
        kernel = _kernel()
        code = int(row.item(at + 1))
        if code == kernel._NOT_CONVEX:
            failed = _failed_shape(n, p, "not_strictly_convex")
            failed.solve_time = 0.0 if start is None else _clock() - start
            return failed
        status = "max_iter" if code == kernel._SOLVED else kernel.STATUS_NAMES[code]
    result = _new(SDNResult)  # (attributes set one by one: Python keeps them inline)
    result.x = row[:n]
    result.z = row[n : n + p]
    result.converged = converged
    result.status = status
    result.iterations = int(row.item(at))
    result.residual = residual
    result._row = row  # (info: built from the row's tail when first read)
    result._method = method
    result._info = None
    result.solve_time = 0.0 if start is None else _clock() - start
    return result


_TAIL = 7  # kernel output entries after x and z (see sdn_kernel._implicit_batch)
_ARRAY = np.ndarray
_FLOAT = np.dtype(float)
_clock = time.perf_counter
_new = object.__new__
_implicit_batch = None  # sdn_kernel._implicit_batch once compile_kernel has run
_NO_START = np.zeros(0)  # z0 of a cold start: empty
_COMPILE_TIME = [0.0]
_COMPILED = [False]
_SINGLE = [None]  # _implicit_batch's compiled code for solve (_entry_point)
_COMPILE_LOCK = threading.Lock()


def compile_kernel() -> float:
    """Compile (or load from numba's cache) the ``implicit`` kernel; seconds it took.

    Called by the first ``implicit`` solve of a process, before its timer starts (so
    compilation is never inside a solve time), or earlier by whoever wants it out of the
    way; later calls return the time of the first. There is one compiled entry point,
    ``_implicit_batch``, for one signature: a single solve is a batch of one.
    """
    global _implicit_batch
    with _COMPILE_LOCK:
        if not _COMPILED[0]:
            start = time.perf_counter()
            kernel = _kernel()._implicit_batch
            data = block_of(np.eye(2), np.ones(2), np.eye(2), np.array([0, -np.inf]), np.ones(2))
            args = (data, 2, 2, _NO_START, 1e-9, 1e-9, 500, 1e-8, np.empty(2 + 2 + _TAIL))
            kernel(*args)
            _COMPILE_TIME[0] = time.perf_counter() - start
            _SINGLE[0] = _entry_point(kernel, args)
            _implicit_batch = kernel  # (solve calls it once it is set: compiled by now)
            _COMPILED[0] = True
    return _COMPILE_TIME[0]


def _entry_point(kernel: object, args: tuple) -> object:
    """The compiled code behind numba's dispatcher ``kernel`` for the types of ``args``,
    callable without the dispatcher's type resolution of every argument (about 0.2 us of a
    few-us solve); ``kernel`` itself when it is the function compiled at install, without
    numba, or when numba's internals differ.

    It checks no types: ``solve`` calls it only with the arrays it made or checked (flat,
    C-contiguous floats), Python ints and the solver's options (floats and an int).
    """
    if not hasattr(kernel, "overloads"):  # the build's function (compiled.aot): no dispatcher
        return kernel
    try:
        from numba import typeof

        return kernel.overloads[tuple(typeof(a) for a in args)].entry_point
    except Exception:  # pragma: no cover - pure Python, or another numba
        return kernel


def _kernel() -> ModuleType:
    """``solvers.sdn_kernel``, imported on first use: it imports numba, which ``import
    solvers`` (``formcli --help``, ``validate``) should not pay for."""
    global _KERNEL
    if _KERNEL is None:
        from . import sdn_kernel

        _KERNEL = sdn_kernel
    return _KERNEL


_KERNEL: ModuleType | None = None


def _c(a: object) -> np.ndarray:
    """``a`` as a C-contiguous float array (no copy when it already is one): the kernel's
    only signature."""
    return np.ascontiguousarray(a, dtype=float)


def _norm(a: np.ndarray) -> float:
    return float(np.max(np.abs(a), initial=0.0))


def _failed(qp: QP, status: str) -> Result:
    return _failed_shape(qp.n, qp.p, status)


def _failed_shape(n: int, p: int, status: str) -> Result:
    return Result(np.full(n, np.nan), np.full(p, np.nan), False, status, 0, float("inf"), 0.0)
