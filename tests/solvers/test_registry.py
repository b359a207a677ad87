"""The solver registry: built-in names, other qpsolvers backends, plugins, `formcli solvers`."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import sys
from pathlib import Path

import entry_points
import formcli.solvers.registry as registry
import numpy as np
import pytest
import qpsolvers
from formcli.solvers import QP, SolverUnavailable, UnknownSolver, available_solvers, get_solver
from paths import PAPER, ROOT
from typer.testing import CliRunner

from formcli.cli.main import app
from formcli.log.reader import read_log, summarize

PLUGIN_DIR = Path(__file__).parents[1] / "plugin_example"
runner = CliRunner()


@pytest.fixture
def plugin(monkeypatch):
    """The example plugin "installed": its directory (with a dist-info) on sys.path."""
    monkeypatch.syspath_prepend(str(PLUGIN_DIR))
    importlib.invalidate_caches()
    yield importlib.import_module("formcli_example_plugin")
    sys.modules.pop("formcli_example_plugin", None)


def test_built_in_names_are_registered():
    names = set(registry.registered_solvers())
    assert {"sdn", "osqp", "proxsuite", "cvxpy"} <= names
    assert {"daqp", "clarabel", "highs", "scs", "piqp", "quadprog"} <= names
    assert {"sdn", "osqp", "proxsuite", "cvxpy"} <= set(available_solvers())


def test_every_installed_qpsolvers_backend_has_a_name():
    own_name = {"proxqp": "proxsuite"}  # qpsolvers' name -> ours
    names = set(registry.registered_solvers())
    for backend in qpsolvers.available_solvers:
        assert own_name.get(backend, backend) in names, backend


def test_unknown_name():
    with pytest.raises(UnknownSolver, match="unknown solver 'nosuch'.*osqp"):
        get_solver("nosuch")


def test_missing_backend_is_unavailable_not_an_import_error(monkeypatch):
    builtin = dict(registry._BUILTIN)
    builtin["ghost"] = ("formcli.solvers.ghost_backend_:GhostSolver", "ghost-qp")
    monkeypatch.setattr(registry, "_BUILTIN", builtin)
    with pytest.raises(SolverUnavailable) as info:
        get_solver("ghost")
    assert not isinstance(info.value, ImportError)
    assert "'ghost-qp'" in str(info.value) and "pip install ghost-qp" in str(info.value)
    assert "ghost" not in available_solvers()
    listed = {i.name: i for i in registry.solver_infos()}
    assert not listed["ghost"].available and "pip install ghost-qp" in listed["ghost"].reason


def test_other_qpsolvers_backends_register_only_when_importable(monkeypatch):
    # "json" stands for an importable package qpsolvers does not know: registered, unavailable
    monkeypatch.setattr(
        registry, "_QPSOLVERS_OTHERS", {"fakeqp": "json", "absent": "no_such_module_xyz"}
    )
    entries = registry.registered_solvers()
    assert "absent" not in entries
    assert entries["fakeqp"].source == "qpsolvers"
    with pytest.raises(SolverUnavailable, match=r"qpsolvers\[fakeqp\]"):
        get_solver("fakeqp")


def test_generic_qpsolvers_backend_solves():
    from formcli.solvers.qpsolvers_ import generic

    solver = generic("daqp")()  # as if daqp had no module of its own
    qp = QP(W=np.eye(2), c=[-3.0, 1.0], E=np.eye(2), l=[-1.0, -1.0], h=[1.0, 1.0])
    r = solver.solve(qp)
    assert r.converged and r.status == "solved"
    np.testing.assert_allclose(r.x, [1.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(r.z, [-2.0, 0.0], atol=1e-9)
    assert r.iterations == 0 and r.info["iterations_reported"] is False


def test_plugin_is_discovered(plugin):
    entry = registry.registered_solvers()["example"]
    assert entry.source == "plugin" and entry.package == "formcli-example-plugin"
    info = {i.name: i for i in registry.solver_infos()}["example"]
    assert info.available and info.version == "0.1.0" and info.warm_start is True
    qp = QP(W=np.eye(2), c=[1.0, 1.0], E=np.eye(2), l=[0.0, 0.0], h=[1.0, 1.0])
    r = get_solver("example").solve(qp)
    assert r.converged and r.info["plugin"] == "formcli-example-plugin"


def test_plugin_runs_from_the_command_line(plugin, tmp_path):
    out = tmp_path / "plugin.mcap"
    before = plugin.ExampleSolver.calls
    result = runner.invoke(
        app,
        ["run", str(PAPER), "--solver", "example", "--steps", "5"]
        + [
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    assert plugin.ExampleSolver.calls - before >= 5 * 3  # one QP per robot per step at least
    summary = summarize(read_log(out))
    assert summary["solver"] == "example"
    assert summary["solver_stats"]["not_converged"] == 0


def test_solvers_command_lists_every_solver(plugin):
    result = runner.invoke(app, ["solvers"])
    assert result.exit_code == 0, result.output
    for name in ("sdn", "osqp", "proxsuite", "cvxpy", "example"):
        assert name in result.output
    for header in ("available", "version", "warm start"):
        assert header in result.output


def test_solvers_command_json(plugin):
    result = runner.invoke(app, ["solvers", "--json"])
    assert result.exit_code == 0, result.output
    listed = {s["name"]: s for s in json.loads(result.stdout)["solvers"]}
    assert {"sdn", "osqp", "proxsuite", "cvxpy", "example"} <= set(listed)
    for s in listed.values():
        assert set(s) >= {"name", "source", "available", "version", "warm_start", "reason"}
    assert listed["osqp"]["available"] and listed["osqp"]["warm_start"] is True
    assert listed["cvxpy"]["warm_start"] is False
    assert listed["example"]["source"] == "plugin" and listed["example"]["version"] == "0.1.0"


# ------------------------------------------------------------------------- broken plugins

BROKEN_MODULES = {
    "formcli_broken_import": 'raise RuntimeError("plugin bug :x: [red]not markup")\n',
    "formcli_broken_attr": "NOT_A_SOLVER = 1\n",
    "formcli_broken_init": (
        "class Solver:\n"
        "    supports_warm_start = False\n"
        "    def __init__(self, **options):\n"
        "        raise RuntimeError('no licence')\n"
    ),
}
BROKEN_PLUGINS = {  # entry-point name -> value
    "broken": "formcli_broken_import:Solver",  # the module raises on import
    "noattr": "formcli_broken_attr:Solver",  # the attribute is missing
    "notcallable": "formcli_broken_attr:NOT_A_SOLVER",  # the attribute is no solver
    "badinit": "formcli_broken_init:Solver",  # the solver raises when made
}


@pytest.fixture
def broken_plugins(monkeypatch, tmp_path):
    """Entry points of broken plugins, "installed" in the registry's entry-point lookup."""
    entry_points.install(monkeypatch, list(BROKEN_PLUGINS.items()), BROKEN_MODULES, tmp_path)
    yield
    for module in BROKEN_MODULES:
        sys.modules.pop(module, None)


@pytest.mark.parametrize(
    ("name", "error"),
    [
        ("broken", "RuntimeError: plugin bug :x: [red]not markup"),
        ("noattr", "AttributeError: module 'formcli_broken_attr' has no attribute 'Solver'"),
        ("notcallable", "TypeError: formcli_broken_attr:NOT_A_SOLVER is a int, not callable"),
    ],
)
def test_a_broken_plugin_is_unavailable_with_its_entry_point_and_error(broken_plugins, name, error):
    with pytest.raises(SolverUnavailable) as info:
        get_solver(name)
    message = str(info.value)
    assert f"plugin solver '{name}'" in message
    assert f"entry point '{name} = {BROKEN_PLUGINS[name]}'" in message
    assert error in message
    assert name not in available_solvers()
    listed = {i.name: i for i in registry.solver_infos()}[name]
    assert not listed.available and listed.reason == message


def test_run_with_a_broken_plugin_exits_2_naming_it(broken_plugins, tmp_path):
    for name, error in (("broken", "RuntimeError"), ("noattr", "AttributeError")):
        out = tmp_path / f"{name}.mcap"
        args = ["run", str(PAPER), "--solver", name, "--steps", "2", "--out", str(out)]
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
        assert f"plugin solver '{name}'" in result.output and error in result.output
        assert not out.exists()


def test_run_with_a_plugin_that_raises_when_made_exits_2(broken_plugins, tmp_path):
    out = tmp_path / "badinit.mcap"
    args = ["run", str(PAPER), "--solver", "badinit", "--steps", "2", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
    assert "solver 'badinit' cannot be created (RuntimeError: no licence)" in result.output


def test_compare_with_a_broken_plugin_exits_2_naming_it(broken_plugins):
    for name in ("broken", "noattr"):
        result = runner.invoke(app, ["compare", str(PAPER), "--solvers", f"sdn,{name}"])
        assert result.exit_code == 2, result.output
        assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
        assert f"plugin solver '{name}'" in result.output


def test_solvers_command_lists_broken_plugins_verbatim(broken_plugins):
    result = runner.invoke(app, ["solvers"])
    assert result.exit_code == 0, result.output
    rows = {line.split("│")[1].strip(): line for line in result.output.splitlines() if "│" in line}
    for name in ("broken", "noattr", "notcallable"):
        assert " no " in rows[name] and "plugin" in rows[name]
    # the reason is plain text: no emoji for ":x:", no style eaten for "[red]"
    assert ":x:" in result.output and "[red]not" in result.output and "❌" not in result.output
    result = runner.invoke(app, ["solvers", "--json"])
    listed = {s["name"]: s for s in json.loads(result.stdout)["solvers"]}
    assert not listed["broken"]["available"]
    assert "RuntimeError: plugin bug :x: [red]not markup" in listed["broken"]["reason"]


def test_the_listing_without_imports_agrees_with_importing_every_backend():
    # `formcli solvers` reads the built-in backends' availability from what is installed and
    # their warm start from a table; importing them must tell the same
    quick = {i.name: i for i in registry.solver_infos()}
    slow = {i.name: i for i in registry.solver_infos(import_backends=True)}
    assert quick.keys() == slow.keys()
    assert set(registry._BUILTIN_WARM_START) == set(registry._BUILTIN)
    for name in registry._BUILTIN:
        assert (quick[name].available, quick[name].version) == (
            slow[name].available,
            slow[name].version,
        ), name
        if slow[name].available:
            assert quick[name].warm_start == slow[name].warm_start, name


def test_the_adapter_imports_table_is_what_the_adapters_import():
    # `formcli solvers` reads the built-in adapters' imports from a table instead of parsing
    # each file; it must name exactly the adapters of _BUILTIN and what their sources import
    adapters = {target.partition(":")[0] for target, _ in registry._BUILTIN.values()}
    assert set(registry._ADAPTER_IMPORTS) == adapters
    for module, names in registry._ADAPTER_IMPORTS.items():
        assert registry._module_imports(module, known=False) == names, module
        assert registry._module_imports(module) == names, module


def test_a_builtin_whose_module_is_missing_is_listed_unavailable(monkeypatch):
    builtin = dict(registry._BUILTIN)
    builtin["ghost2"] = ("formcli.solvers.osqp_:OSQPSolver", "osqp")
    monkeypatch.setattr(registry, "_BUILTIN", builtin)
    monkeypatch.setattr(
        registry, "_BUILTIN_WARM_START", {**registry._BUILTIN_WARM_START, "ghost2": True}
    )
    monkeypatch.setattr(registry, "_importable", lambda module: module != "osqp")
    info = {i.name: i for i in registry.solver_infos()}["ghost2"]
    assert not info.available and "module 'osqp' is not installed" in info.reason
    assert "pip install osqp" in info.reason


# ------------------------------------------- plugins whose name is taken (issue 11, §2)


@pytest.fixture
def clashing_plugins(plugin, monkeypatch):
    """The example plugin registered under a built-in's name, and twice under one name."""
    value = "formcli_example_plugin:ExampleSolver"
    points = [("osqp", value), ("twice", value), ("twice", "formcli_other:Solver")]
    entry_points.install(monkeypatch, points)


def test_plugins_whose_name_is_taken_are_reported(clashing_plugins):
    entries = registry.registered_solvers()
    assert entries["osqp"].source == "builtin"  # the built-in is kept...
    assert entries["twice"].target == "formcli_example_plugin:ExampleSolver"  # ...and the first
    warnings = registry.ignored_plugins()
    assert len(warnings) == 2
    assert (
        "plugin solver 'osqp' (entry point 'osqp = formcli_example_plugin:ExampleSolver'"
        in (warnings[0])
    )
    assert "is ignored: the built-in solver 'osqp' has that name" in warnings[0]
    assert "'twice = formcli_other:Solver'" in warnings[1]
    assert "the plugin 'twice = formcli_example_plugin:ExampleSolver'" in warnings[1]
    assert registry.ignored_plugins(["sdn"]) == []
    assert registry.ignored_plugins(["twice"]) == warnings[1:]


def test_solvers_command_and_runs_warn_about_them(clashing_plugins, tmp_path):
    result = runner.invoke(app, ["solvers", "--json"])
    assert result.exit_code == 0
    assert result.stdout.count("warning: plugin solver") == 0  # the JSON stays clean
    json.loads(result.stdout)
    assert result.stderr.count("warning: plugin solver") == 2
    out = tmp_path / "r.mcap"
    args = ["run", str(PAPER), "--solver", "osqp", "--steps", "1", "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "warning: plugin solver 'osqp'" in result.stderr
    assert "the built-in solver 'osqp' has that name and is used instead" in result.stderr
    result = runner.invoke(app, ["run", str(PAPER), "--steps", "1", "--out", str(out), "--force"])
    assert "warning" not in result.stderr  # sdn is not concerned


def test_missing_builtin_solvers_get_a_short_note_naming_the_extra(monkeypatch):
    """At 80 columns each missing solver's note is one line, and the extra that installs it
    is named (not `pip install piqp` in a seven-line paragraph)."""
    real = registry._missing_modules

    def missing(target: str):
        return ["piqp"] if "piqp_" in target else real(target)

    monkeypatch.setattr(registry, "_missing_modules", missing)
    result = CliRunner().invoke(app, ["solvers"], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    row = [line for line in result.output.splitlines() if line.startswith("│ piqp ")]
    assert len(row) == 1 and "extra [backends]" in row[0], result.output
    assert max(len(line) for line in result.output.splitlines()) <= 80
    assert 'pip install "formcli[backends]"' in " ".join(result.output.split())
    info = {i.name: i for i in registry.solver_infos()}["piqp"]
    assert not info.available and "formcli[backends]" in info.reason  # --json: the whole reason


def test_daqp_comes_with_the_base_install():
    """`compare --reference daqp` (README, docs/COMPARE.md) works after `pip install .`."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    import tomllib

    project = tomllib.loads(text)["project"]
    assert any(d.startswith("daqp>=") for d in project["dependencies"])
    assert not any(d.startswith("daqp") for d in project["optional-dependencies"]["backends"])
    extra = {d.split(">=")[0] for d in project["optional-dependencies"]["backends"]}
    assert extra == set(registry.BACKENDS_EXTRA)
