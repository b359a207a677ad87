"""OSQP (operator-splitting QP solver) through its own Python interface, osqp >= 1.0.

Supports: warm start (primal and dual), equality rows, one-sided and infinite bounds (OSQP
takes the two-sided rows ``l <= E x <= h`` as they are, infinite sides included).
The solver keeps its set-up between calls: a QP with the same shapes and sparsity pattern as
the previous one is handled with ``update`` (new W, E values and vectors) instead of a new
``setup``, the pattern an MPC loop wants. OSQP's multipliers ``y`` are returned as
``z = -y`` (the SDN convention). Tolerances: ``eps_abs = eps_rel = 1e-9``. Iterations:
OSQP's ``info.iter`` (a multiple of its termination-check interval, 25). ``converged`` is
True only for OSQP's status "solved" and a passed KKT audit (``reference``);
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
        Relative tolerance of the KKT audit (``reference``).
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
        self._shape: tuple[int, int] | None = None
        self._upper: tuple[np.ndarray, np.ndarray] = (np.zeros(0, int), np.zeros(0, int))

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        # The MPC's W and E are dense and keep their shapes, so the set-up uses their full
        # dense pattern (explicit zeros included) and each later QP only refreshes the values
        # in CSC order: no sparse conversion per solve, as an MPC user of OSQP would write it.
        n, p = qp.n, qp.p
        if self._solver is None or (n, p) != self._shape:
            rows = np.concatenate([np.arange(j + 1) for j in range(n)])
            cols = np.concatenate([np.full(j + 1, j) for j in range(n)])
            self._upper = (rows, cols)  # the upper triangle, column by column (CSC order)
            indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
            P = sp.csc_matrix((qp.W[self._upper], rows, indptr), shape=(n, n))
            A = _dense_csc(qp.E)
            self._solver = osqp.OSQP()
            self._solver.setup(P=P, q=qp.c, A=A, l=qp.l, u=qp.h, verbose=False, **self.settings)
            self._shape = (n, p)
        else:
            self._solver.update(
                q=qp.c, l=qp.l, u=qp.h, Px=qp.W[self._upper], Ax=qp.E.ravel(order="F")
            )
        if warm_start is not None:
            self._solver.warm_start(x=warm_start.x, y=-np.asarray(warm_start.z))
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        if status == "interrupted":
            # OSQP catches SIGINT itself while it solves (its own handler replaces Python's)
            # and returns this status: the user's Ctrl-C, not a solver failure. Raised as
            # Python's SIGINT would be, so that a run stops as at any other moment.
            raise KeyboardInterrupt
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


def _dense_csc(E: np.ndarray) -> sp.csc_matrix:
    """``E`` (p, n) as a CSC matrix that stores every entry, zeros included."""
    p, n = E.shape
    indptr = np.arange(n + 1) * p
    indices = np.tile(np.arange(p), n)
    return sp.csc_matrix((E.ravel(order="F"), indices, indptr), shape=(p, n))
