"""Solver registry: built-in backends by name, third-party ones by entry point.

Third-party solvers register a ``Solver`` subclass (or a factory taking ``**options``) in the
entry-point group ``formcli.solvers``::

    [project.entry-points."formcli.solvers"]
    mysolver = "mypackage.module:MySolver"

Backends are imported only when asked for, so a missing optional dependency costs nothing
until that solver is requested, and then raises ``SolverUnavailable`` with the fix.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from .base import Solver

ENTRY_POINT_GROUP = "formcli.solvers"

# name -> ("module:attribute", pip package that provides the backend)
_BUILTIN: dict[str, tuple[str, str]] = {
    "sdn": ("solvers.sdn:SDNSolver", "numpy"),
    "osqp": ("solvers.osqp_:OSQPSolver", "osqp"),
}


class SolverUnavailable(RuntimeError):
    """The named solver is registered but cannot be imported here."""


class UnknownSolver(KeyError):
    """No solver is registered under the name."""

    def __str__(self) -> str:  # KeyError quotes its message otherwise
        return str(self.args[0])


@dataclass(frozen=True)
class SolverEntry:
    """Where a solver comes from and how to load it."""

    name: str
    target: str
    package: str
    source: str  # "builtin" or "plugin"

    def load(self) -> Callable[..., Solver]:
        module_name, _, attr = self.target.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise SolverUnavailable(
                f"solver '{self.name}' needs the Python package '{self.package}', which could "
                f"not be imported ({exc}); install it with `pip install {self.package}`"
            ) from exc
        return getattr(module, attr)


def _entries() -> dict[str, SolverEntry]:
    found = {
        name: SolverEntry(name, target, package, "builtin")
        for name, (target, package) in _BUILTIN.items()
    }
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in found:
            package = ep.dist.name if ep.dist is not None else ep.value.split(".")[0]
            found[ep.name] = SolverEntry(ep.name, ep.value, package, "plugin")
    return found


def registered_solvers() -> dict[str, SolverEntry]:
    """Every registered solver, available or not, by name."""
    return _entries()


def available_solvers() -> list[str]:
    """Names of the registered solvers whose backend imports on this machine."""
    names = []
    for name, entry in _entries().items():
        try:
            entry.load()
        except (SolverUnavailable, AttributeError):
            continue
        names.append(name)
    return names


def get_solver(name: str = "sdn", **options: Any) -> Solver:
    """Create the solver registered as ``name`` with backend ``options``.

    Raises
    ------
    UnknownSolver
        No solver has that name.
    SolverUnavailable
        The solver's backend package is not installed.
    """
    entries = _entries()
    if name not in entries:
        known = ", ".join(sorted(entries))
        raise UnknownSolver(f"unknown solver '{name}'; registered solvers: {known}")
    return entries[name].load()(**options)
