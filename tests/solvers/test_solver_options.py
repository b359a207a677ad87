"""Solver options are checked as the solver will take them (issue 11, rows 18-19): `validate`,
`run` and `compare` refuse what would fail at run time, with exit 2 and the scenario field.

The SDN checks its own options' types and ranges when it is made; the other backends are
probed with a one-variable QP (``registry.check_solver``), whose failure shows in the result
(status ``error``, invalid settings, no finite answer) as often as in an exception.
"""

from __future__ import annotations

import os
import sys

import entry_points
import formcli.solvers.registry as registry
import pytest
from cli_helpers import assert_user_error, invoke
from formcli.solvers import get_solver
from paths import PAPER

from formcli.errors import SolverSetupError

PAPER_TEXT = PAPER.read_text(encoding="utf-8")


def _with_solver(tmp_path, name: str, options: str):
    path = tmp_path / "o.yaml"
    text = PAPER_TEXT.replace("  name: sdn", f"  name: {name}\n  options: {{{options}}}", 1)
    path.write_text(text, encoding="utf-8")
    return path


BAD = [
    ("cvxpy", "solver: NOPE", "The solver NOPE is not installed"),
    ("scs", "max_iters: 'x'", "cannot be interpreted as an integer"),
    ("proxsuite", "eps_abs: -1", "no finite answer"),
    ("piqp", "eps_abs: -1", "invalid_settings"),
    ("osqp", "eps_abs: abc", "incompatible function arguments"),
    ("quadprog", "foo: 1", "unexpected keyword argument 'foo'"),
    ("sdn", "atol: -1", "atol must be a finite number >= 0 (found -1)"),
    ("sdn", "rtol: -1e-9", "rtol must be a finite number >= 0"),
    ("sdn", "atol: true", "atol must be a number (found True)"),
    ("sdn", "atol: 'x'", "atol must be a number (found 'x')"),
    ("sdn", "atol: 0, rtol: 0", "atol and rtol are both 0"),
    ("sdn", "max_iter: 2.5", "max_iter must be a whole number (found 2.5)"),
    ("sdn", "max_iter: -5", "max_iter must be at least 1 (found -5)"),
    ("sdn", "max_iter: 0", "max_iter must be at least 1 (found 0)"),
    ("sdn", "max_iter: true", "max_iter must be a whole number (found True)"),
    ("sdn", "dt0: 0", "dt0 must be a finite number > 0"),
    # whole numbers no float holds (YAML reads them as Python ints): said, not numpy's words
    (
        "sdn",
        f"atol: 1{'0' * 400}",
        "atol must be a finite number >= 0 (found a whole number of 401 digits)",
    ),
    (
        "sdn",
        f"dt0: -1{'0' * 400}",
        "dt0 must be a finite number > 0 (found a whole number of 401 digits)",
    ),
    (
        "sdn",
        f"max_iter: 1{'0' * 400}",
        "max_iter must be at most 1,000,000,000 (found a whole number of 401 digits)",
    ),
    ("sdn", "method: 5", "unknown SDN method 5"),
    (  # every bad option at once, not only the first
        "sdn",
        "method: rk4, atol: -1, max_iter: 2.5",
        "unknown SDN method 'rk4' (choose one of implicit, euler); atol must be a finite "
        "number >= 0 (found -1); max_iter must be a whole number (found 2.5)",
    ),
]


@pytest.mark.parametrize("name, options, words", BAD)
def test_validate_refuses_options_that_fail_at_run_time(tmp_path, name, options, words):
    path = _with_solver(tmp_path, name, options)
    result = invoke("validate", path)
    assert_user_error(result, f"{path}:", "solver.options: ", f"solver '{name}'", words)
    assert len(result.output.strip().splitlines()) == 1, result.output  # one line


@pytest.mark.parametrize("name, options, words", [BAD[1], BAD[4], BAD[6], BAD[11]])
def test_run_and_compare_refuse_them_too(tmp_path, name, options, words):
    path = _with_solver(tmp_path, name, options)
    before = sorted(os.listdir(tmp_path))
    assert_user_error(invoke("run", path, "--steps", 1), "solver.options", words)
    reference = "osqp" if name != "osqp" else "sdn"
    result = invoke("compare", path, "--solvers", name, "--reference", reference, "--steps", 1)
    assert_user_error(result, "--solvers: ", f"{path}:", "solver.options", words)
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    "name, options",
    [("sdn", {"max_iter": 1}), ("sdn", {"atol": 0, "rtol": 1e-9}), ("osqp", {"max_iter": 1})],
)
def test_valid_options_that_may_not_converge_pass(name, options):
    registry.check_solver(name, options)  # a finite answer within max_iter: the options are fine


def test_the_sdn_checks_its_options_when_made():
    for options, kind in (({"atol": -1}, ValueError), ({"max_iter": 2.5}, TypeError)):
        with pytest.raises(kind):
            get_solver("sdn", **options)
    # a whole number past Python's limit of digits for an int's string (no YAML reads one;
    # the API takes it): refused in the options' words, not int-to-string's
    huge = 10 ** (sys.get_int_max_str_digits() + 10)
    for name, words in (("atol", "a finite number >= 0"), ("max_iter", "at most 1,000,000,000")):
        with pytest.raises(
            ValueError, match=f"{name} must be {words} .found a whole number of more"
        ):
            get_solver("sdn", **{name: huge})
    solver = get_solver("sdn", atol=1e-8, rtol=0, max_iter=3, dt0=1.0)
    assert (solver.atol, solver.rtol, solver.max_iter, solver.dt0) == (1e-8, 0.0, 3, 1.0)


# ------------------------------------------------ compare: --steps, and set-up errors


def test_compare_steps_beyond_the_scenario_exit_2():
    result = invoke("compare", PAPER, "--solvers", "sdn", "--steps", 100_000)
    assert_user_error(result, "--steps 100000: the scenario has 400 steps", "use at most 400")


RAISING_PLUGIN = """
from formcli.solvers import Solver


class Solver_(Solver):
    name = "raises"

    def _solve(self, qp, warm_start):
        raise RuntimeError("plugin bug in solve")
"""


@pytest.fixture
def raising_plugin(monkeypatch, tmp_path):
    """A plugin whose solve raises, "installed" in the registry's entry-point lookup."""
    points = [("raises", "formcli_raising_plugin:Solver_")]
    entry_points.install(monkeypatch, points, {"formcli_raising_plugin": RAISING_PLUGIN}, tmp_path)
    yield
    sys.modules.pop("formcli_raising_plugin", None)


@pytest.mark.parametrize("flags", [("--solvers", "sdn,raises"), ("--reference", "raises")])
def test_compare_with_a_plugin_whose_solve_raises_exits_2(raising_plugin, flags):
    result = invoke("compare", PAPER, "--steps", 1, "--solvers", "sdn", *flags)
    assert_user_error(result, f"{flags[0]}: solver 'raises' fails", "plugin bug in solve")


def test_run_with_a_plugin_whose_solve_raises_exits_2(raising_plugin, tmp_path):
    out = tmp_path / "r.mcap"
    result = invoke("run", PAPER, "--solver", "raises", "--steps", 1, "--out", out)
    assert_user_error(result, "solver 'raises' fails", "plugin bug in solve")
    assert not out.exists()


def test_check_solver_names_the_options_field():
    with pytest.raises(SolverSetupError) as info:
        registry.check_solver("sdn", {"atol": -1}, ("solver", "name"), ("solver", "options"))
    assert info.value.loc == ("solver", "options")
