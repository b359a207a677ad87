"""HiGHS (its active-set QP solver, highspy >= 1.5) through qpsolvers.

Supports: equality rows, one-sided and infinite bounds (two-sided rows become two inequality
rows). No warm start through qpsolvers. Tolerances: primal and dual feasibility, optimality
and KKT tolerances 1e-9, and the QP regularisation (default 1e-7, which shifts the
multipliers by that much) 1e-12. Iterations: not reported through qpsolvers (0).

HiGHS prints a banner on the process's standard output when its first ``Highs`` object is
made; this module makes that object at import with file descriptor 1 pointed at /dev/null,
so that no solve writes to standard output (``formcli compare --json`` stays parseable).
"""

from __future__ import annotations

import os
import sys

import highspy

from .qpsolvers_ import QpsolversSolver


class HiGHSSolver(QpsolversSolver):
    """HiGHS through qpsolvers; settings are HiGHS option names and values."""

    name = "highs"
    backend = "highs"
    sparse = True
    iterations_reported = False
    defaults = {
        "output_flag": False,
        "primal_feasibility_tolerance": 1e-9,
        "dual_feasibility_tolerance": 1e-9,
        "optimality_tolerance": 1e-9,
        "kkt_tolerance": 1e-9,
        "qp_regularization_value": 1e-12,
    }


def _swallow_banner() -> None:
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


_swallow_banner()
