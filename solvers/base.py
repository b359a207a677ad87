"""The base class every solver backend derives from."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar, Protocol

import numpy as np

from .problem import QP, Result


class WarmStart(Protocol):
    """Anything with a primal ``x`` (shape (n,)) and multipliers ``z`` (shape (p,))."""

    x: np.ndarray
    z: np.ndarray


class Solver:
    """A QP solver behind the common interface.

    Subclasses set ``name`` and ``supports_warm_start``, take their options as keyword
    arguments in ``__init__`` and implement ``_solve``; they may implement ``_check``.

    Timing, the same for every backend: ``solve`` times the call to ``_solve`` with
    ``time.perf_counter`` and stores the seconds in ``Result.solve_time``. Inside the timer is
    everything ``_solve`` does: converting the QP to the backend's form (matrix formats, the
    split of two-sided rows), the backend's set-up or update for this QP, the solve with the
    backend's own stopping test, and mapping its multipliers back to the SDN's convention.
    Outside it: the check of the warm start's shapes, and ``_check``, an audit run after the
    timer stops (the reference backends recompute the KKT residuals there to decide
    ``converged``; see ``reference``). One-off costs paid when a solver is made (the
    SDN's kernel compilation, reported as its ``compile_time``) are never inside the timer.
    """

    name: ClassVar[str] = ""
    supports_warm_start: ClassVar[bool] = False
    #: True when ``__init__`` rejects every bad option itself, so that checking a scenario
    #: need not solve a probe QP (which, for the SDN, would load its compiled kernel).
    checks_options_when_made: ClassVar[bool] = False

    def __init__(self, **options: Any) -> None:
        self.options = options

    def solve(self, qp: QP, warm_start: WarmStart | None = None) -> Result:
        """Solve ``qp``, optionally starting from a previous solution.

        Parameters
        ----------
        qp : QP
            The problem.
        warm_start : object with ``x`` and ``z``, optional
            A previous ``Result`` (or anything with ``x`` and ``z`` of matching shapes).
            Ignored by solvers without warm-start support, and when the shapes differ.

        Returns
        -------
        Result
        """
        if warm_start is not None and not _fits(qp, warm_start):
            warm_start = None
        start = time.perf_counter()
        result = self._solve(qp, warm_start)
        result.solve_time = time.perf_counter() - start
        return self._check(qp, result)

    def _solve(self, qp: QP, warm_start: WarmStart | None) -> Result:
        raise NotImplementedError

    def _check(self, qp: QP, result: Result) -> Result:
        """Post-solve audit, outside the timer; returns ``result`` unchanged by default."""
        return result

    def __repr__(self) -> str:
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"{type(self).__name__}({opts})"


def _fits(qp: QP, warm_start: WarmStart) -> bool:
    x = getattr(warm_start, "x", None)
    z = getattr(warm_start, "z", None)
    return (
        x is not None
        and z is not None
        and np.shape(x) == (qp.n,)
        and np.shape(z) == (qp.p,)
        and math.isfinite(float(np.sum(x)) + float(np.sum(z)))  # NaN/inf make it non-finite
    )
