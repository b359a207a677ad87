"""OSQP (operator-splitting QP solver) through its own Python interface, osqp >= 1.0.

Supports: warm start (primal and dual), equality rows, one-sided and infinite bounds (OSQP
takes the two-sided rows ``l <= E x <= h`` as they are, infinite sides included).
The solver keeps its set-up between calls: a QP with the same shapes and sparsity pattern as
the previous one is handled with ``update`` (new W, E values and vectors) instead of a new
``setup``, the pattern an MPC loop wants. OSQP's multipliers ``y`` are returned as
``z = -y`` (the SDN convention). Tolerances: ``eps_abs = eps_rel = 1e-9``. Iterations:
OSQP's ``info.iter`` (a multiple of its termination-check interval, 25). ``converged`` is
True only for OSQP's status "solved" and a passed KKT audit (``solvers.reference``);
``residual`` is the audit's ``max(primal, dual)`` residual (OSQP's own are in ``info``).
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from .base import WarmStart
from .problem import QP, Result
from .reference import ReferenceSolver


class OSQPSolver(ReferenceSolver):
    """OSQP with set-up reuse across calls.

    Parameters
    ----------
    audit_tol : float
        Relative tolerance of the KKT audit (``solvers.reference``).
    **settings
        OSQP settings (``eps_abs``, ``eps_rel``, ``max_iter``, ``polishing`` ...).
        ``verbose`` is always False. Defaults: eps_abs = eps_rel = 1e-9, polishing off
        (OSQP prints a line on stdout each time it polishes).
    """

    name = "osqp"
    supports_warm_start = True
    defaults = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100_000, "polishing": False}

    def __init__(self, **settings) -> None:
        super().__init__(**settings)
        self._solver: osqp.OSQP | None = None
        self._pattern: tuple | None = None

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        P = sp.triu(sp.csc_matrix(qp.W), format="csc")
        A = sp.csc_matrix(qp.E)
        pattern = (
            P.shape,
            A.shape,
            P.indices.tobytes(),
            A.indices.tobytes(),
            P.indptr.tobytes(),
            A.indptr.tobytes(),
        )
        if self._solver is None or pattern != self._pattern:
            self._solver = osqp.OSQP()
            self._solver.setup(P=P, q=qp.c, A=A, l=qp.l, u=qp.h, verbose=False, **self.settings)
            self._pattern = pattern
        else:
            self._solver.update(q=qp.c, l=qp.l, u=qp.h, Px=P.data, Ax=A.data)
        if warm_start is not None:
            self._solver.warm_start(x=warm_start.x, y=-np.asarray(warm_start.z))
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        converged = status == "solved"
        x = np.asarray(res.x, dtype=float)
        z = -np.asarray(res.y, dtype=float)
        residual = max(float(res.info.prim_res), float(res.info.dual_res))  # audited later
        return Result(
            x=x,
            z=z,
            converged=converged,
            status="solved" if converged else status.replace(" ", "_"),
            iterations=int(res.info.iter),
            residual=residual,
            solve_time=0.0,
            info={
                "backend_status": status,
                "osqp_status": status,
                "osqp_residual": residual,
                "polished": int(getattr(res.info, "status_polish", 0)),
            },
        )
