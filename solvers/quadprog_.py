"""quadprog (Goldfarb-Idnani dual active set, quadprog >= 0.1.11) through qpsolvers.

Supports: equality rows, one-sided and infinite bounds (two-sided rows become two inequality
rows). No warm start, no tolerance setting (the method is exact up to rounding; the audit
still checks). Needs a positive definite ``W``. Iterations: quadprog's iteration count.
"""

from __future__ import annotations

import qpsolvers
import quadprog  # noqa: F401 - a missing package makes the solver unavailable, not broken

from .qpsolvers_ import QpsolversSolver


class QuadprogSolver(QpsolversSolver):
    """quadprog through qpsolvers; no settings besides ``audit_tol``."""

    name = "quadprog"
    backend = "quadprog"

    def _iterations(self, solution: qpsolvers.Solution) -> int | None:
        iterations = solution.extras.get("iterations")
        return None if iterations is None else int(iterations[0])
