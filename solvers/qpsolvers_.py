"""Reference backends through qpsolvers (>= 4.4): the shared machinery, and any other backend.

Every qpsolvers backend gets the QP as a ``qpsolvers.Problem`` with ``G x <= g`` and
``A x = b`` (``convert``: equality rows to ``A``, each finite side of the other rows to
a row of ``G``, infinite sides dropped), dense or CSC as the backend prefers, and is called
through ``qpsolvers.solve_problem``. Its multipliers come back as ``z`` in the SDN convention
and ``converged`` is audited (``reference``). Inside the solve timer: the conversion,
qpsolvers' own conversion to the backend's format, the backend's set-up and solve.

The backends with their own module (``daqp_``, ``clarabel_``, ``highs_``, ``scs_``, ``piqp_``,
``quadprog_``) set tight tolerances and read the iteration count where qpsolvers passes it on
(ProxQP has its own interface, ``proxsuite_``: see there why). Any other
installed qpsolvers backend is registered under its qpsolvers name through
``GenericQpsolversSolver`` (``generic``): backend default tolerances, no warm start,
iterations not reported (0), audited like the others.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import numpy as np
import qpsolvers
import scipy.sparse as sp

from .base import WarmStart
from .convert import Rows, inequality_form, z_from_multipliers
from .problem import QP, Result
from .reference import ReferenceSolver


class QpsolversSolver(ReferenceSolver):
    """A qpsolvers backend behind the common interface.

    Subclasses set ``name``, ``backend`` (the qpsolvers name), ``sparse`` (True when the
    backend wants CSC matrices), ``defaults`` (backend settings, tight tolerances) and, when
    they warm-start, ``supports_warm_start`` and ``_warm_kwargs``; ``_iterations`` and
    ``_backend_status`` read the backend's extras.

    Parameters
    ----------
    audit_tol : float
        Relative tolerance of the KKT audit (``reference``).
    **settings
        Backend settings forwarded to ``qpsolvers.solve_problem``.
    """

    backend: ClassVar[str] = ""
    sparse: ClassVar[bool] = False

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        rows = Rows.of(qp)
        G, g, A, b = inequality_form(qp, rows)
        W = 0.5 * (qp.W + qp.W.T)
        if self.sparse:
            W = sp.csc_matrix(W)
            G = None if G is None else sp.csc_matrix(G)
            A = None if A is None else sp.csc_matrix(A)
        problem = qpsolvers.Problem(W, qp.c, G, g, A, b)
        kwargs: dict[str, Any] = dict(self.settings)
        if warm_start is not None and self.supports_warm_start:
            kwargs.update(self._warm_kwargs(rows, warm_start))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # failures are reported in status instead
                solution = qpsolvers.solve_problem(problem, solver=self.backend, **kwargs)
        except Exception as exc:  # a backend failure is a status, not a crash
            return _failed(qp, f"{type(exc).__name__}: {exc}")
        found = bool(solution.found) and solution.x is not None
        x = np.full(qp.n, np.nan) if solution.x is None else np.asarray(solution.x, dtype=float)
        z = z_from_multipliers(rows, solution.z, solution.y) if found else np.full(qp.p, np.nan)
        iterations = self._iterations(solution)
        return Result(
            x=x,
            z=z,
            converged=found,
            status="solved" if found else self._backend_status(solution, found),
            iterations=0 if iterations is None else int(iterations),
            residual=float("inf"),
            solve_time=0.0,
            info={"backend_status": self._backend_status(solution, found)},
        )

    def _warm_kwargs(self, rows: Rows, warm_start: WarmStart) -> dict[str, Any]:
        """Backend keyword arguments that warm-start it from ``warm_start``."""
        return {"initvals": np.asarray(warm_start.x, dtype=float)}

    def _iterations(self, solution: qpsolvers.Solution) -> int | None:
        """The backend's iteration count, or None when it does not report one."""
        return None

    def _backend_status(self, solution: qpsolvers.Solution, found: bool) -> str:
        """The backend's own status word."""
        return "found" if found else "not_found"


class GenericQpsolversSolver(QpsolversSolver):
    """Any installed qpsolvers backend without a module of its own (backend defaults)."""

    iterations_reported = False


def generic(backend: str) -> type[GenericQpsolversSolver]:
    """A solver class for the qpsolvers backend ``backend``, registered under that name.

    Raises
    ------
    ImportError
        The backend is not installed (qpsolvers does not list it).
    """
    if backend not in qpsolvers.available_solvers:
        raise ImportError(f"qpsolvers does not find the backend '{backend}'")
    return type(
        f"Qpsolvers_{backend}",
        (GenericQpsolversSolver,),
        {"name": backend, "backend": backend, "__doc__": f"qpsolvers backend '{backend}'."},
    )


def _failed(qp: QP, message: str) -> Result:
    nan = np.full(qp.n, np.nan)
    info = {"backend_status": "error", "error": message}
    return Result(nan, np.full(qp.p, np.nan), False, "error", 0, float("inf"), 0.0, info)
