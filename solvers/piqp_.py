"""PIQP (proximal interior point, piqp >= 0.4) through qpsolvers, dense back-end.

Supports: equality rows, one-sided and infinite bounds (two-sided rows become two inequality
rows). No warm start (interior point). Tolerances: ``eps_abs`` 1e-9, ``eps_rel`` 0, duality
gap ``eps_duality_gap_abs`` 1e-9. Iterations: PIQP's ``info.iter``.
"""

from __future__ import annotations

import piqp  # noqa: F401 - a missing package makes the solver unavailable, not broken
import qpsolvers

from .qpsolvers_ import QpsolversSolver


class PIQPSolver(QpsolversSolver):
    """PIQP through qpsolvers (``backend="dense"``); settings are PIQP settings attributes."""

    name = "piqp"
    backend = "piqp"
    defaults = {
        "backend": "dense",
        "eps_abs": 1e-9,
        "eps_rel": 0.0,
        "eps_duality_gap_abs": 1e-9,
        "eps_duality_gap_rel": 0.0,
    }

    def _iterations(self, solution: qpsolvers.Solution) -> int | None:
        info = solution.extras.get("info")
        return None if info is None else int(info.iter)

    def _backend_status(self, solution: qpsolvers.Solution, found: bool) -> str:
        info = solution.extras.get("info")
        return "found" if info is None else str(info.status).rsplit(".", 1)[-1].lower()
