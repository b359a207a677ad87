"""SCS (splitting conic solver, scs >= 3.2) through qpsolvers.

Supports: warm start (primal only, through qpsolvers' ``initvals``), equality rows (zero cone),
one-sided and infinite bounds (two-sided rows become two rows of the nonnegative cone).
Tolerances: ``eps_abs`` and ``eps_rel`` 1e-9, up to 100000 iterations; a first-order method,
so expect many iterations on ill-conditioned QPs. Iterations: SCS's ``info["iter"]``.
"""

from __future__ import annotations

import qpsolvers
import scs  # noqa: F401 - a missing package makes the solver unavailable, not broken

from .qpsolvers_ import QpsolversSolver


class SCSSolver(QpsolversSolver):
    """SCS through qpsolvers; settings as ``scs.solve`` (``eps_abs``, ``max_iters`` ...)."""

    name = "scs"
    backend = "scs"
    sparse = True
    supports_warm_start = True
    defaults = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 100_000}

    def _iterations(self, solution: qpsolvers.Solution) -> int | None:
        iterations = solution.extras.get("iter")
        return None if iterations is None else int(iterations)

    def _backend_status(self, solution: qpsolvers.Solution, found: bool) -> str:
        return str(solution.extras.get("status", "found" if found else "not_found"))
