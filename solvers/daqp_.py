"""DAQP (dual active-set QP solver, daqp >= 0.5) through qpsolvers.

Supports: warm start (primal only: DAQP picks its first active set from the rows nearly
active at ``x``; qpsolvers passes no dual start), equality rows, one-sided and infinite bounds
(two-sided rows become two inequality rows). Needs a positive definite ``W``. Tolerances:
``primal_tol`` 1e-9 (DAQP's ``dual_tol`` default 1e-12 kept). Iterations: not reported
through qpsolvers, which keeps only the multipliers of DAQP's ``info`` (0).
"""

from __future__ import annotations

import daqp  # noqa: F401 - a missing package makes the solver unavailable, not broken

from .qpsolvers_ import QpsolversSolver


class DAQPSolver(QpsolversSolver):
    """DAQP through qpsolvers; settings as ``daqp.solve`` (``primal_tol``, ``iter_limit``)."""

    name = "daqp"
    backend = "daqp"
    supports_warm_start = True
    iterations_reported = False
    defaults = {"primal_tol": 1e-9}
