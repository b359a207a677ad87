"""Clarabel (interior point, clarabel >= 0.7) through qpsolvers.

Supports: equality rows (zero cone), one-sided and infinite bounds (two-sided rows become two
rows of the nonnegative cone). No warm start (interior point). Tolerances: ``tol_gap_abs``,
``tol_gap_rel`` and ``tol_feas`` 1e-9. Iterations: not reported through qpsolvers (0).
"""

from __future__ import annotations

import clarabel  # noqa: F401 - a missing package makes the solver unavailable, not broken
import qpsolvers

from .qpsolvers_ import QpsolversSolver


class ClarabelSolver(QpsolversSolver):
    """Clarabel through qpsolvers; settings are ``clarabel.DefaultSettings`` attributes."""

    name = "clarabel"
    backend = "clarabel"
    sparse = True
    iterations_reported = False
    defaults = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}

    def _backend_status(self, solution: qpsolvers.Solution, found: bool) -> str:
        status = solution.extras.get("status")
        return ("found" if found else "not_found") if status is None else str(status)
