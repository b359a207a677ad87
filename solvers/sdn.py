"""The simplified dual neural network (Liu & Wang, IEEE TNN 17(6), 2006; paper §III.B).

The network has one neuron per row of ``E``::

    state:   eps dz/dt = F(z) = -E v + g(E v - z)
    output:  v = W^{-1} (E' z - c)
    g(w)_i = clip(w_i, l_i, h_i)

and is globally convergent to the optimum of any strictly convex QP; its equilibrium ``z*`` is
the QP's dual solution in the SDN convention (``W v + c = E' z``, ``z_i >= 0`` on a row at its
lower bound, ``<= 0`` at its upper bound). Solving a QP means simulating this ODE until it is
at an equilibrium.

Two integrators of the same ODE (time in units of ``eps``):

``method="implicit"`` (default)
    Linearly implicit (Rosenbrock-Euler) steps with adaptive step size. ``F`` is piecewise
    linear: within one activation pattern ``D`` (rows with ``l < E v - z < h``) its Jacobian
    is ``J = -(I - D) M - D`` with ``M = E W^{-1} E'``. A step solves
    ``(I - dt J) dz = dt F(z)``, which is exact for the linear piece; ``dt`` grows while the
    equilibrium residual falls (pseudo-transient continuation) and shrinks when a step would
    raise it, so far from the optimum the iterate follows the network's trajectory and near it
    the steps become the piece's exact equilibrium. Typically 2-10 steps per MPC QP.
``method="euler"``
    Plain forward-Euler steps ``z += dt F(z)`` with ``dt = 1 / (1 + lambda_max(M))``, the
    textbook simulation. Slow and, on ill-conditioned QPs, often short of the tolerance within
    ``max_iter``: it is kept for comparison, and says so in its status.

Stopping test (both methods): ``residual = ||F(z)||_inf = ||E v - g(E v - z)||_inf``, which
is zero exactly at the optimum (it measures the bound violation on saturated rows and the
multiplier of rows that should be inactive). The network has converged when
``residual <= atol + rtol * max(1, ||E v||_inf)``; ``converged`` is never True
otherwise, and ``status`` is then ``"max_iter"``.

Supports: warm start (from a previous ``z``), equality rows (``l == h``), one-sided and
infinite bounds. Needs ``W`` symmetric positive definite (status ``"not_strictly_convex"``
otherwise). Infeasible constraints leave the network without an equilibrium: it reports
``"max_iter"`` with the residual it reached, never ``"solved"``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .base import Solver, WarmStart
from .problem import QP, Result, dual_residual, primal_residual

METHODS = ("implicit", "euler")


class SDNSolver(Solver):
    """Simplified dual network simulated to equilibrium.

    Parameters
    ----------
    method : {"implicit", "euler"}
        Integrator of the network's ODE (see module docstring).
    atol, rtol : float
        Absolute and relative tolerance on the equilibrium residual.
    max_iter : int, optional
        Integration steps before giving up; 500 for ``implicit``, 100000 for ``euler``.
    dt0 : float
        ``implicit`` only: first step size, in units of ``eps / lambda`` where ``lambda`` is
        the mean diagonal of ``M`` (so that the saturated rows' time scale is 1).
    """

    name = "sdn"
    supports_warm_start = True

    def __init__(
        self,
        method: str = "implicit",
        atol: float = 1e-9,
        rtol: float = 1e-9,
        max_iter: int | None = None,
        dt0: float = 1.0,
        max_newton: int = 30,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"unknown SDN method '{method}'; choose one of {', '.join(METHODS)}")
        if max_iter is None:
            max_iter = 500 if method == "implicit" else 100_000
        super().__init__(
            method=method, atol=atol, rtol=rtol, max_iter=max_iter, dt0=dt0, max_newton=max_newton
        )
        self.method = method
        self.atol = float(atol)
        self.rtol = float(rtol)
        self.max_iter = int(max_iter)
        self.dt0 = float(dt0)
        self.max_newton = int(max_newton)

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        try:
            factor = scipy.linalg.cho_factor(qp.W, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return _failed(qp, "not_strictly_convex")
        W_inv_Et = scipy.linalg.cho_solve(factor, qp.E.T, check_finite=False)  # (n, p)
        W_inv_c = scipy.linalg.cho_solve(factor, qp.c, check_finite=False)  # (n,)
        network = _Network(qp, qp.E @ W_inv_Et, qp.E @ W_inv_c)
        z0 = np.zeros(qp.p) if warm_start is None else np.array(warm_start.z, dtype=float)
        if self.method == "implicit":
            z, iterations = self._integrate_implicit(network, z0)
        else:
            z, iterations = self._integrate_euler(network, z0)
        residual, Ev = network.residual(z)
        x = W_inv_Et @ z - W_inv_c
        threshold = self.tolerance(Ev, z)
        converged = bool(residual <= threshold)
        return Result(
            x=x,
            z=z,
            converged=converged,
            status="solved" if converged else "max_iter",
            iterations=iterations,
            residual=residual,
            solve_time=0.0,
            info={
                "method": self.method,
                "tolerance": threshold,
                "primal_residual": primal_residual(qp, x),
                "dual_residual": dual_residual(qp, x, z),
            },
        )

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

    def _integrate_implicit(self, net: _Network, z: np.ndarray) -> tuple[np.ndarray, int]:
        if net.p == 0:
            return z, 0
        # Row scaling E -> S E (the same QP; z -> S^-1 z): first unit diagonal of M, then a
        # common factor that brings lambda_max(M) <= 1. Then z -> z + F(z) is an averaged map,
        # -F is monotone, and each implicit-Euler step is the resolvent (I - dt F)^-1: well
        # defined and convergent for every dt > 0 (the proximal-point method), so dt can grow
        # without bound and the last steps land on the equilibrium.
        diag = np.diag(net.M)
        S = 1.0 / np.sqrt(np.where(diag > 1e-300, diag, 1.0))
        M_jacobi = S[:, None] * net.M * S[None, :]
        bound = min(float(np.trace(M_jacobi)), float(np.max(np.sum(np.abs(M_jacobi), axis=1))))
        S = S / np.sqrt(max(bound, 1e-300))
        scaled = net.scaled(S)
        s = S
        y = z / s
        dt = self.dt0
        steps = 0
        while steps < self.max_iter:
            F, Ev, _ = net.rhs(s * y)
            if _norm(F) <= self.tolerance(Ev, s * y):
                break
            y_next, newton = scaled.implicit_euler_step(y, dt, self.max_newton)
            steps += newton
            if y_next is None:  # Newton cycled between pieces: a shorter step always converges
                dt = max(dt / 10.0, 1e-3)
                continue
            y = y_next
            dt = min(dt * 10.0, 1e300)
        return s * y, steps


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

    def residual(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        F, Ev, _ = self.rhs(z)
        return _norm(F), Ev

    def scaled(self, s: np.ndarray) -> _Network:
        """The same network for rows scaled by ``s`` (p,): ``E -> diag(s) E``, ``l, h -> s l, s h``."""
        net = object.__new__(_Network)
        net.M = s[:, None] * self.M * s[None, :]
        net.q, net.l, net.h, net.p = s * self.q, s * self.l, s * self.h, self.p
        return net

    def implicit_euler_step(
        self, z: np.ndarray, dt: float, max_newton: int
    ) -> tuple[np.ndarray | None, int]:
        """One implicit-Euler step ``y = z + dt F(y)``, solved by Newton's method.

        ``F`` is piecewise linear, so Newton's iterate is exact as soon as it stays in one
        activation pattern. Returns ``(y, newton_iterations)``, or ``(None, iterations)`` when
        Newton has not settled within ``max_newton`` iterations.
        """
        y = z.copy()
        tol = 1e-13 * (1.0 + _norm(z)) * (1.0 + dt)
        F, _, w = self.rhs(y)
        H = y - dt * F - z
        size = float(np.linalg.norm(H))
        for iteration in range(1, max_newton + 1):
            if _norm(H) <= tol:
                return y, iteration
            linear = (w > self.l) & (w < self.h)
            d = self._newton_direction(H, linear, dt)
            # Newton on a piecewise-linear map can cycle between pieces; backtracking on
            # ||H|| (the direction is a descent direction of it) prevents that.
            t = 1.0
            while True:
                y_try = y + t * d
                F, _, w_try = self.rhs(y_try)
                H_try = y_try - dt * F - z
                size_try = float(np.linalg.norm(H_try))
                if size_try <= (1.0 - 1e-4 * t) * size or t < 1e-6:
                    break
                t *= 0.5
            if t < 1e-6 and size_try >= size:
                break
            y, w, H, size = y_try, w_try, H_try, size_try
        if _norm(H) <= tol:
            return y, max_newton
        return None, max_newton

    def _newton_direction(self, H: np.ndarray, linear: np.ndarray, dt: float) -> np.ndarray:
        """Solve ``(I + dt ((I - D) M + D)) d = -H`` for ``d`` (shape (p,)).

        Rows in the linear region decouple (``d_D = -H_D / (1 + dt)``); the saturated rows
        then need ``(I/dt + M_SS) d_S = -H_S/dt - M_SD d_D``.
        """
        d = np.empty_like(H)
        d[linear] = -H[linear] / (1.0 + dt)
        sat = ~linear
        if np.any(sat):
            M_ss = self.M[np.ix_(sat, sat)]
            rhs = -H[sat] / dt - self.M[np.ix_(sat, linear)] @ d[linear]
            lhs = M_ss + np.eye(M_ss.shape[0]) / dt
            try:
                d[sat] = scipy.linalg.solve(lhs, rhs, assume_a="pos", check_finite=False)
            except (np.linalg.LinAlgError, ValueError):
                d[sat] = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        return d


def _norm(a: np.ndarray) -> float:
    return float(np.max(np.abs(a), initial=0.0))


def _failed(qp: QP, status: str) -> Result:
    nan = np.full(qp.n, np.nan)
    return Result(nan, np.full(qp.p, np.nan), False, status, 0, float("inf"), 0.0)
