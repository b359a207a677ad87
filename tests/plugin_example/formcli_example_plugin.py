"""A third-party solver plugin, laid out as an installed distribution would be.

``formcli_example_plugin-0.1.0.dist-info/entry_points.txt`` registers ``ExampleSolver`` as
``example`` in the entry-point group ``formcli.solvers``; putting this directory on
``sys.path`` "installs" it (``tests/solvers/test_registry.py``). The solver wraps the built-in OSQP
backend under its own name and counts its calls.
"""

from __future__ import annotations

from formcli.solvers import QP, Result, Solver, get_solver


class ExampleSolver(Solver):
    """OSQP under another name; ``calls`` counts the QPs solved by every instance."""

    name = "example"
    supports_warm_start = True
    calls = 0

    def __init__(self, **options) -> None:
        super().__init__(**options)
        self._inner = get_solver("osqp", **options)

    def _solve(self, qp: QP, warm_start) -> Result:
        ExampleSolver.calls += 1
        result = self._inner.solve(qp, warm_start=warm_start)
        result.info["plugin"] = "formcli-example-plugin"
        return result
