"""What the reference backends share: an audit of the KKT conditions after every solve.

A backend's own verdict ("solved", "found", "optimal") is measured in its own units, often
after preconditioning, and some backends say "found" with no tolerance at all. So every
reference backend's ``converged`` is True only when the backend says it solved the QP **and**
the point it returned passes this audit, in the QP's own units and the SDN's multiplier
convention (the qpbenchmark residuals of ``problem``)::

    primal_residual(x)    <= audit_tol * max(1, ||E x||_inf)
    dual_residual(x, z)   <= audit_tol * max(1, ||W x||_inf, ||c||_inf, ||E' z||_inf)
    duality_gap(x, z)     <= audit_tol * max(1, |x' W x|, |c' x|, |l' z+ - h' z-|)

``residual`` is ``max(primal_residual, dual_residual)``; ``info`` holds the three residuals,
``backend_status`` (the backend's own word), ``audit_tol`` and ``iterations_reported``
(False when the backend does not report iterations, whose count is then 0). A backend that
says it solved but fails the audit has status ``"inaccurate"``. The audit runs after the solve
timer stops (``Solver._check``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .base import Solver
from .problem import QP, Result, dual_residual, duality_gap, primal_residual

AUDIT_TOL = 1e-7
"""Default relative tolerance of the audit (the backends themselves are asked for 1e-9)."""


class ReferenceSolver(Solver):
    """A reference backend whose ``converged`` is audited (see module docstring).

    Parameters
    ----------
    audit_tol : float
        Relative tolerance of the audit (default ``AUDIT_TOL``).
    **settings
        The backend's own settings, merged over the class's ``defaults``.
    """

    defaults: ClassVar[dict[str, Any]] = {}
    iterations_reported: ClassVar[bool] = True

    def __init__(self, audit_tol: float = AUDIT_TOL, **settings: Any) -> None:
        merged = {**self.defaults, **settings}
        super().__init__(audit_tol=audit_tol, **merged)
        self.audit_tol = float(audit_tol)
        self.settings = merged

    def _check(self, qp: QP, result: Result) -> Result:
        x, z = result.x, result.z
        found = bool(result.converged)
        if x is None or z is None or not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
            result.x = np.full(qp.n, np.nan) if x is None else np.asarray(x, dtype=float)
            result.z = np.full(qp.p, np.nan) if z is None else np.asarray(z, dtype=float)
            primal = dual = gap = float("inf")
            passed = False
        else:
            primal, dual, gap, passed = audit(qp, x, z, self.audit_tol)
        result.converged = found and passed
        if result.converged:
            result.status = "solved"
        elif found:
            result.status = "inaccurate"
        result.residual = max(primal, dual)
        result.info.update(
            primal_residual=primal,
            dual_residual=dual,
            duality_gap=gap,
            audit_tol=self.audit_tol,
            iterations_reported=self.iterations_reported,
        )
        return result


def audit(qp: QP, x: np.ndarray, z: np.ndarray, tol: float) -> tuple[float, float, float, bool]:
    """The qpbenchmark residuals of ``(x, z)`` and whether all pass at relative ``tol``.

    Parameters
    ----------
    qp : QP
    x : ndarray, shape (n,)
        Primal point.
    z : ndarray, shape (p,)
        Multipliers in the SDN convention.
    tol : float
        Relative tolerance (see module docstring for the scales).

    Returns
    -------
    primal, dual, gap : float
        ``primal_residual`` (row units), ``dual_residual`` (cost per variable unit),
        ``duality_gap`` (cost units).
    passed : bool
    """
    primal = primal_residual(qp, x)
    dual = dual_residual(qp, x, z)
    gap = duality_gap(qp, x, z)
    primal_scale, dual_scale, gap_scale = kkt_scales(qp, x, z)
    passed = primal <= tol * primal_scale and dual <= tol * dual_scale and gap <= tol * gap_scale
    return primal, dual, gap, bool(passed)


def kkt_scales(qp: QP, x: np.ndarray, z: np.ndarray) -> tuple[float, float, float]:
    """The magnitudes the audit's tolerance is relative to, for the primal residual (row
    units), the dual residual (cost per variable unit) and the duality gap (cost units)::

        max(1, ||E x||_inf)
        max(1, ||W x||_inf, ||c||_inf, ||E' z||_inf)
        max(1, |x' W x|, |c' x|, |l' z+ - h' z-|)
    """
    zp, zm = np.maximum(z, 0.0), np.maximum(-z, 0.0)
    with np.errstate(invalid="ignore"):
        bound = np.sum(np.where(zp > 0, qp.l * zp, 0.0)) - np.sum(np.where(zm > 0, qp.h * zm, 0.0))
    primal_scale = max(1.0, _inf(qp.E @ x))
    dual_scale = max(1.0, _inf(qp.W @ x), _inf(qp.c), _inf(qp.E.T @ z))
    gap_scale = max(1.0, abs(float(x @ qp.W @ x)), abs(float(qp.c @ x)), abs(float(bound)))
    return primal_scale, dual_scale, gap_scale


def _inf(a: np.ndarray) -> float:
    return float(np.max(np.abs(a), initial=0.0))
