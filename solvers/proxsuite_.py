"""ProxQP (proxsuite >= 0.6) through its own Python interface, dense back-end.

Not through qpsolvers: ProxQP takes two-sided rows ``l <= C x <= u`` natively, with infinite
sides, so the QP is passed as it is (equality rows as ``A x = b``, every other row with a
finite side as a row of ``C``, free rows dropped). Through qpsolvers' ``G x <= h`` form
ProxQP 0.8 reported some feasible test QPs (equality rows plus two-sided rows) as primal
infeasible; passed directly it solved all of them.

Supports: warm start (primal ``x`` and both multipliers, from the SDN's ``z``), set-up reuse
(a QP with the same size and row split as the previous one is handled with ``update``,
preconditioner recomputed, instead of a new ``init``), equality rows, one-sided and infinite
bounds. Tolerances: ``eps_abs`` 1e-9, ``eps_rel`` 0, duality gap checked at 1e-9; the primal
infeasibility test at ``eps_primal_inf`` 1e-12 (its default, 1e-4, stopped one of the
generated feasible test QPs as infeasible). A cold start begins from zero
(``NO_INITIAL_GUESS``). Iterations: ``info.iter``.
Multipliers: ProxQP's ``y``, ``z`` satisfy ``W x + c + A' y + C' z = 0``, so ``z_sdn = -z``
and ``-y`` on equality rows. ``converged`` is audited (``reference``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import proxsuite

from .base import WarmStart
from .problem import QP, Result
from .reference import ReferenceSolver

_proxqp = proxsuite.proxqp
_SOLVED = _proxqp.QPSolverOutput.PROXQP_SOLVED


class ProxsuiteSolver(ReferenceSolver):
    """ProxQP (dense) with set-up reuse across calls.

    Parameters
    ----------
    audit_tol : float
        Relative tolerance of the KKT audit (``reference``).
    **settings
        Attributes of ``proxsuite.proxqp.Settings`` (``eps_abs``, ``max_iter``, ...).
    """

    name = "proxsuite"
    supports_warm_start = True
    defaults = {
        "eps_abs": 1e-9,
        "eps_rel": 0.0,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-9,
        "eps_duality_gap_rel": 0.0,
        "eps_primal_inf": 1e-12,
        "max_iter": 10_000,
    }
    #: For the option probe (``registry.check_solver``): options that keep ProxQP from
    #: converging (``eps_abs: -1``) ran its defaults' 15 million inner iterations, a minute.
    probe_settings = {"max_iter": 50, "max_iter_in": 50}

    def __init__(self, **settings: Any) -> None:
        super().__init__(**settings)
        self._solver: Any = None
        self._key: tuple | None = None

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        eq = (qp.l == qp.h) & np.isfinite(qp.l)
        ineq = ~eq & (np.isfinite(qp.l) | np.isfinite(qp.h))
        eq_rows, in_rows = np.flatnonzero(eq), np.flatnonzero(ineq)
        A, b = qp.E[eq_rows], qp.l[eq_rows]
        C, lo, up = qp.E[in_rows], qp.l[in_rows], qp.h[in_rows]
        W = 0.5 * (qp.W + qp.W.T)
        key = (qp.n, eq_rows.tobytes(), in_rows.tobytes())
        if self._solver is None or key != self._key:
            self._solver = _proxqp.dense.QP(qp.n, eq_rows.size, in_rows.size)
            for option, value in self.settings.items():
                setattr(self._solver.settings, option, value)
            self._solver.settings.verbose = False
            self._solver.init(W, qp.c, A, b, C, lo, up)
            self._key = key
        else:
            self._solver.update(W, qp.c, A, b, C, lo, up, update_preconditioner=True)
        if warm_start is None:
            self._solver.settings.initial_guess = _proxqp.InitialGuess.NO_INITIAL_GUESS
            self._solver.solve()
        else:
            z = np.asarray(warm_start.z, dtype=float)
            self._solver.settings.initial_guess = _proxqp.InitialGuess.WARM_START
            self._solver.solve(np.asarray(warm_start.x, dtype=float), -z[eq_rows], -z[in_rows])
        res = self._solver.results
        found = res.info.status == _SOLVED
        z = np.zeros(qp.p)
        z[eq_rows] = -np.asarray(res.y)
        z[in_rows] = -np.asarray(res.z)
        status = str(res.info.status).rsplit(".", 1)[-1].lower()
        return Result(
            x=np.array(res.x, dtype=float),
            z=z,
            converged=found,
            status="solved" if found else status.removeprefix("proxqp_"),
            iterations=int(res.info.iter),
            residual=float("inf"),
            solve_time=0.0,
            info={"backend_status": status},
        )
