"""formcli: model predictive control of leader-follower robot formations.

The Python API (``formcli.api``, documented in docs/API.md) is available from the package:
``formcli.load``, ``formcli.run``, ``formcli.read_run``, ``formcli.read_steps``,
``formcli.Run``, ``formcli.SolverStats``, ``formcli.FormationVerdict``,
``formcli.ScenarioError`` and ``formcli.UserError`` (what every bad argument raises). They
are imported on first use, so that ``import formcli`` alone loads neither the solvers nor pandas.
"""

from __future__ import annotations

from typing import Any

from formcli import _moved

__version__ = "0.1.0"

_moved.install()  # the modules' old names (formcli.closed_loop, ...) for one release

_API = (
    "FormationVerdict",
    "Run",
    "ScenarioError",
    "SolverStats",
    "UserError",
    "load",
    "read_run",
    "run",
    "read_steps",
)

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        from formcli import api

        return getattr(api, name)
    raise AttributeError(f"module 'formcli' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
