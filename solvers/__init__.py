"""QP solvers for formcli: the simplified dual network and reference backends.

>>> from formcli.solvers import QP, get_solver, available_solvers
>>> result = get_solver("sdn").solve(QP(W=..., c=..., E=..., l=..., h=...))
"""

from .base import Solver
from .problem import QP, Result, dual_residual, duality_gap, primal_residual
from .registry import (
    SolverInfo,
    SolverUnavailable,
    UnknownSolver,
    available_solvers,
    get_solver,
    registered_solvers,
    solver_infos,
)

__all__ = [
    "QP",
    "Result",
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
