"""What the light commands import (issue 13, start-up): a structural check, never a timing.

Each command runs in a fresh interpreter (``python -m formcli`` as a user runs it), and the
modules it loaded are read back from ``sys.modules``. ``--help``, ``schema`` and ``solvers``
must start without the heavy libraries: numpy (~0.1 s), numba (~0.4 s), scipy, cvxpy,
matplotlib, yaml and pydantic (``schema`` prints the shipped ``schema.json``), nor
markdown-it and pygments, which typer's rich help imports (formcli's help defers them:
``formcli/cli/rich_help.py``). The timings
themselves are in ``benchmarks/bench_speed.py`` (section 2) and docs/PERFORMANCE.md.
"""

from __future__ import annotations

import pytest
from paths import PAPER
from probes import run_probe

from formcli.compiled import aot

# Runs the command as `python -m formcli` does, then writes its exit code and loaded modules.
_PROBE = """
import json, sys
out, *args = sys.argv[1:]
sys.argv = ["formcli", *args]
from formcli.__main__ import main
try:
    main()
    code = 0
except SystemExit as exc:
    code = exc.code or 0
with open(out, "w") as f:
    json.dump({"code": code, "modules": sorted(sys.modules)}, f)
"""

# Libraries no light command may load (the loop, the solvers, the log, the figures, sweeps).
_NEVER = (
    "numba",
    "scipy",
    "cvxpy",
    "matplotlib",
    "osqp",
    "proxsuite",
    "qpsolvers",
    "mcap",
    "google.protobuf",
    "pandas",
    "dask",
    "pyarrow",
)

# Nor the scenario's models and file reader (``schema`` prints the shipped schema.json as it
# is), nor what typer's rich help imports for every --help and formcli's defers (rich_help.py).
_LIGHT_NEVER = (
    "numpy",
    "pydantic",
    "yaml",
    "rich.markdown",
    "markdown_it",
    "rich.traceback",
    "rich.syntax",
    "pygments",
)

_LIGHT = [
    ("--help",),
    ("run", "--help"),
    ("compare", "--help"),
    ("schema", "--help"),
    ("solvers",),
    ("solvers", "--json"),
    ("schema",),
]


def _loaded(tmp_path, *args: str) -> set[str]:
    report = run_probe(_PROBE, tmp_path / "modules.json", *args)
    assert report["code"] == 0, f"formcli {' '.join(args)} exited {report['code']}"
    return set(report["modules"])


@pytest.mark.parametrize("args", _LIGHT, ids=" ".join)
def test_light_commands_load_no_heavy_library(tmp_path, args):
    modules = _loaded(tmp_path, *args)
    assert "formcli.cli.main" in modules  # the probe ran the command line
    for name in (*_NEVER, *_LIGHT_NEVER):
        assert name not in modules, f"formcli {' '.join(args)} imports {name}"


def test_schema_prints_the_shipped_file_without_the_models(tmp_path):
    """``schema`` reads ``formcli/scenario/schema.json`` (kept equal to the models' schema by
    tests/scenario/test_schema_file.py) and builds no model."""
    modules = _loaded(tmp_path, "schema")
    assert "formcli.scenario.schema_file" in modules  # the probe printed the shipped file
    for name in ("formcli.scenario.models", "formcli.scenario.load", "formcli.model.rollout"):
        assert name not in modules, f"formcli schema imports {name}"


def test_validate_loads_the_model_but_no_solver_backend_log_or_loop(tmp_path):
    """``validate`` builds each robot's first QP (the compiled rollout, ``formcli.model.rollout``)
    to check its conditioning: the only reason it loads the model's kernels. Nothing of the
    run: no closed loop, no log, no reference backend, no kernel-compile notice, no tables."""
    modules = _loaded(tmp_path, "validate", str(PAPER))
    assert "formcli.model.rollout" in modules  # the conditioning check ran the model
    for name in (
        "formcli.loop.closed_loop",
        "formcli.terminal.warmup",
        "formcli.terminal.tables",
        "formcli.log.files",
        "formcli.compare.comparison",
        "mcap",
        "google.protobuf",
        "cvxpy",
        "matplotlib",
        "osqp",
        "qpsolvers",
        "pandas",
        "dask",
    ):
        assert name not in modules, f"formcli validate imports {name}"


@pytest.mark.skipif(aot.load() is None, reason=aot.status())
def test_validate_with_the_install_s_build_loads_no_numba(tmp_path):
    """With the kernels compiled at install (``formcli.compiled.aot``), the conditioning check runs
    the build's ``step_qps``: no numba, llvmlite or scipy (numba's registries)."""
    modules = _loaded(tmp_path, "validate", str(PAPER))
    assert "formcli._aot" in modules
    for name in ("numba", "llvmlite", "scipy"):
        assert name not in modules, f"formcli validate imports {name}"


# Commands whose output is typer.echo alone: the consoles (rich.console, about 20 ms) are made
# on first use (formcli/terminal/console.py), so they never load them.
_PLAIN_OUTPUT = [("schema",), ("solvers", "--json"), ("validate", str(PAPER))]


@pytest.mark.parametrize("args", _PLAIN_OUTPUT, ids=lambda args: args[0] + " " + args[-1][-10:])
def test_commands_that_print_plain_text_make_no_console(tmp_path, args):
    modules = _loaded(tmp_path, *args)
    for name in ("rich.console", "rich.table", "formcli.terminal.tables"):
        assert name not in modules, f"formcli {' '.join(args)} imports {name}"


def test_run_loads_only_what_the_paper_scenario_uses(tmp_path):
    """``run`` of the paper scenario with the SDN (no noise, no other solver, no --live):
    no reference backend, figure, table library, sweep machinery or live server, and no
    random generator (numpy.random: the scenario draws nothing)."""
    modules = _loaded(
        tmp_path, "run", str(PAPER), "--steps", "2", "--out", str(tmp_path / "r.mcap")
    )
    assert "formcli.loop.closed_loop" in modules and "mcap" in modules  # the probe ran the loop
    for name in (
        "cvxpy",
        "matplotlib",
        "osqp",
        "proxsuite",
        "qpsolvers",
        "daqp",
        "pandas",
        "dask",
        "pyarrow",
        "numpy.random",
        "formcli.compare.comparison",
        "formcli.log.plot",
        "formcli.log.live",
        "formcli.api",
        "rich.markdown",
        "pygments",
    ):
        assert name not in modules, f"formcli run imports {name}"


def test_the_commands_annotations_are_objects_not_strings():
    """typer reads each command's annotations at every start; given as strings (``from
    __future__ import annotations``) it compiles and evaluates each one, about 4 ms of every
    command (formcli/cli/main.py)."""
    import typer.main

    from formcli.cli.main import app

    group = typer.main.get_group(app)
    callbacks = [info.callback for info in app.registered_commands]
    assert len(callbacks) == len(group.commands)
    for callback in callbacks:
        for name, annotation in callback.__annotations__.items():
            assert not isinstance(annotation, str), f"{callback.__qualname__}: {name}"
