"""DAQP (dual active-set QP solver, daqp >= 0.5) through its own Python interface.

DAQP takes the two-sided rows ``l <= E x <= h`` as they are (``daqp.solve(H, f, A, bupper,
blower, sense)``), so no conversion is needed: equality rows get ``sense = 5``, infinite
sides are passed as infinities. Supports: warm start (DAQP's ``dual_start``, from the previous
``z``: the signs pick the first active set), equality rows, one-sided and infinite bounds.
Needs a positive definite ``W``. Tolerances: ``primal_tol`` 1e-9 (DAQP's ``dual_tol`` default
1e-12 kept). Iterations: DAQP's ``info["iterations"]``. Multipliers: DAQP's ``lam`` satisfies
``W x + c + E' lam = 0``, so ``z = -lam``. ``converged`` needs DAQP's exit flag 1 (optimal)
and the KKT audit (``reference``).
"""

from __future__ import annotations

import daqp
import numpy as np

from .base import WarmStart
from .problem import QP, Result
from .reference import ReferenceSolver

_EQUALITY = 5
_OPTIMAL = 1
_FLAGS = {
    2: "soft_optimal",
    -1: "primal_infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "not_positive_definite",
    -6: "initial_active_set_infeasible",
}


class DAQPSolver(ReferenceSolver):
    """DAQP; settings as ``daqp.solve`` (``primal_tol``, ``dual_tol``, ``iter_limit`` ...)."""

    name = "daqp"
    supports_warm_start = True
    defaults = {"primal_tol": 1e-9}

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        sense = np.where(qp.l == qp.h, _EQUALITY, 0).astype(np.int32)
        extra = {}
        if warm_start is not None:
            extra["dual_start"] = -np.asarray(warm_start.z, dtype=float)
        x, _, flag, info = daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense, **self.settings, **extra)
        x = np.asarray(x, dtype=float)
        lam = np.asarray(info.get("lam", np.zeros(qp.p)), dtype=float)
        solved = flag == _OPTIMAL
        return Result(
            x=x,
            z=-lam[: qp.p] if lam.size else np.zeros(qp.p),
            converged=solved,
            status="solved" if solved else _FLAGS.get(int(flag), f"exitflag_{int(flag)}"),
            iterations=int(info.get("iterations", 0)),
            residual=0.0,  # set by the audit
            solve_time=0.0,
            info={"backend_status": int(flag)},
        )
