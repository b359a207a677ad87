"""QP solvers for formcli: the simplified dual network and reference backends.

>>> from formcli.solvers import QP, get_solver, available_solvers
>>> result = get_solver("sdn").solve(QP(W=..., c=..., E=..., l=..., h=...))

``Solver``, ``QP``, ``Result`` and the residuals (numpy) are imported on first use, so that
the registry alone (``formcli solvers``, ``formcli --help``) loads no numpy.

May import of formcli: :mod:`formcli.compiled` only (the SDN's kernel asks
``compiled.aot.load()`` for its compiled build); a solver plugin needs nothing else of
formcli either (docs/ARCHITECTURE.md, "Layers").
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .registry import (
    SolverInfo,
    SolverUnavailable,
    UnknownSolver,
    available_solvers,
    get_solver,
    registered_solvers,
    solver_infos,
)

if TYPE_CHECKING:
    from .base import Solver
    from .problem import QP, Result, ResultBatch, dual_residual, duality_gap, primal_residual

_LAZY = {
    "Solver": "base",
    "QP": "problem",
    "Result": "problem",
    "ResultBatch": "problem",
    "dual_residual": "problem",
    "duality_gap": "problem",
    "primal_residual": "problem",
}

__all__ = [
    "QP",
    "Result",
    "ResultBatch",
    "Solver",
    "SolverInfo",
    "SolverUnavailable",
    "UnknownSolver",
    "available_solvers",
    "dual_residual",
    "duality_gap",
    "get_solver",
    "primal_residual",
    "registered_solvers",
    "solver_infos",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
