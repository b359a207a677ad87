"""CVXPY (>= 1.5) as a modelling layer over a conic or QP solver (Clarabel by default).

The QP is written as a parametrised CVXPY problem (DPP) and kept between calls: a QP whose
size and row split (which rows are equalities, which sides are finite) match the previous
one only updates the parameters, so CVXPY canonicalises once per solver instance, on its
first QP (that first solve is slow; ``formcli compare`` counts it as warm-up). The cost is
``1/2 ||L' x||^2 + c' x`` with ``W = L L'`` (Cholesky, so ``W`` must be positive definite),
the constraints ``G x <= g`` and ``A x = b`` of ``convert`` (equality rows, each
finite side of the other rows; infinite sides dropped).

Supports: equality rows, one-sided and infinite bounds. No warm start (Clarabel is an interior
point method). Tolerances of the default Clarabel: ``tol_gap_abs``, ``tol_gap_rel`` and
``tol_feas`` 1e-9; another ``solver`` (``"OSQP"``, ``"PROXQP"`` ...) gets its own settings
from ``**settings`` only. Iterations: ``solver_stats.num_iters`` (0 when the solver does not
report it). Multipliers: CVXPY's dual of ``G x <= g`` is ``u >= 0`` and that of ``A x == b``
is ``y`` with ``W x + c + G' u + A' y = 0``; ``z`` follows by ``convert``.
"""

from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp
import numpy as np

from .base import WarmStart
from .convert import Rows, inequality_form, z_from_multipliers
from .problem import QP, Result
from .reference import AUDIT_TOL, ReferenceSolver

_SOLVER_DEFAULTS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
}


class CvxpySolver(ReferenceSolver):
    """A parametrised CVXPY problem, solved by ``solver``.

    Parameters
    ----------
    solver : str
        CVXPY solver name (default ``"CLARABEL"``).
    audit_tol : float
        Relative tolerance of the KKT audit (``reference``).
    **settings
        Options for that solver, passed to ``Problem.solve``.
    """

    name = "cvxpy"
    supports_warm_start = False

    def __init__(self, solver: str = "CLARABEL", audit_tol: float = AUDIT_TOL, **settings) -> None:
        self.defaults = _SOLVER_DEFAULTS.get(solver.upper(), {})
        super().__init__(audit_tol=audit_tol, **settings)
        self.options = {"solver": solver, **self.options}
        self.solver = solver
        self._key: tuple | None = None
        self._model: _Model | None = None

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        rows = Rows.of(qp)
        try:
            L = np.linalg.cholesky(0.5 * (qp.W + qp.W.T))
        except np.linalg.LinAlgError:
            return _failed(qp, "not_strictly_convex")
        key = (qp.n, rows.key)
        if self._model is None or key != self._key:
            self._model = _Model(qp.n, rows)
            self._key = key
        model = self._model
        model.set(qp, rows, L)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inaccurate solves show in the status
                model.problem.solve(solver=self.solver, **self.settings)
        except cp.error.SolverError as exc:
            return _failed(qp, "error", str(exc))
        status = str(model.problem.status)
        found = status == cp.OPTIMAL and model.x.value is not None
        if found:
            u = None if model.ineq is None else model.ineq.dual_value
            y = None if model.eq is None else model.eq.dual_value
            x = np.asarray(model.x.value, dtype=float)
            z = z_from_multipliers(rows, u, y)
        else:
            x, z = np.full(qp.n, np.nan), np.full(qp.p, np.nan)
        iterations = model.problem.solver_stats.num_iters
        return Result(
            x=x,
            z=z,
            converged=found,
            status="solved" if found else status,
            iterations=0 if iterations is None else int(iterations),
            residual=float("inf"),
            solve_time=0.0,
            info={"backend_status": status, "cvxpy_solver": self.solver},
        )


class _Model:
    """The parametrised problem for one size and row split."""

    def __init__(self, n: int, rows: Rows) -> None:
        self.x = cp.Variable(n)
        self.Lt = cp.Parameter((n, n))
        self.c = cp.Parameter(n)
        constraints = []
        self.ineq = self.eq = None
        self.G = self.g = self.A = self.b = None
        if rows.m_ineq:
            self.G = cp.Parameter((rows.m_ineq, n))
            self.g = cp.Parameter(rows.m_ineq)
            self.ineq = self.G @ self.x <= self.g
            constraints.append(self.ineq)
        if rows.eq.size:
            self.A = cp.Parameter((rows.eq.size, n))
            self.b = cp.Parameter(rows.eq.size)
            self.eq = self.A @ self.x == self.b
            constraints.append(self.eq)
        cost = 0.5 * cp.sum_squares(self.Lt @ self.x) + self.c @ self.x
        self.problem = cp.Problem(cp.Minimize(cost), constraints)

    def set(self, qp: QP, rows: Rows, L: np.ndarray) -> None:
        """Load ``qp`` (with ``W = L L'``) into the parameters."""
        G, g, A, b = inequality_form(qp, rows)
        self.Lt.value = L.T
        self.c.value = qp.c
        if self.G is not None:
            self.G.value, self.g.value = G, g
        if self.A is not None:
            self.A.value, self.b.value = A, b


def _failed(qp: QP, status: str, message: str = "") -> Result:
    nan = np.full(qp.n, np.nan)
    info = {"backend_status": status, "error": message}
    return Result(nan, np.full(qp.p, np.nan), False, status, 0, float("inf"), 0.0, info)
