"""Floors of the start-up ratios (``bench_speed.py`` section 2): what a command cannot go
below with the libraries it needs, timed as whole processes beside formcli's commands.

    python benchmarks/startup_floor.py typer-help     # a two-command typer app's --help
    python benchmarks/startup_floor.py numba-kernel   # typer, rich, numba, one cached kernel
    python benchmarks/startup_floor.py scenario-libs  # typer, rich, pydantic, yaml, numpy
    python benchmarks/startup_floor.py plugin-table   # entry points, versions, a rich table
    python benchmarks/startup_floor.py run-libs       # scenario-libs, the log's, a progress bar

``typer-help`` is typer's rich help alone (``typer.rich_utils`` imports ``rich.markdown``,
markdown-it and pygments for every ``--help``; formcli's help defers them,
``formcli/cli/rich_help.py``, so it can go below this floor). ``numba-kernel`` is the least any
command
that runs the model pays: numba's import, then, at the first kernel loaded from the cache,
numba's registries (which import ``scipy.linalg`` to find BLAS). ``scenario-libs`` is the
least ``formcli validate`` pays besides the model's kernel: the libraries that read and
check a scenario, each used once as the validation uses it (``import pydantic`` alone
imports almost nothing; its first model loads its plugins through ``importlib.metadata``).
``plugin-table`` is what ``formcli solvers`` needs: the installed packages' entry points of
one group and ten distributions' versions (``importlib.metadata``), printed as a rich table.
``run-libs`` is the least ``formcli run`` imports besides the kernels: ``scenario-libs``,
then the log's libraries (mcap, protobuf, its Foxglove schemas, one message written to an
MCAP file in memory) and rich's progress bar and table; the run's own work (the loop, the
log, the summary read back from it) comes on top.
"""

from __future__ import annotations

import sys


def typer_help() -> None:
    import typer

    app = typer.Typer(add_completion=True, no_args_is_help=True, help="A two-command app.")

    @app.command()
    def first(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
        """The first command."""

    @app.command()
    def second(count: int = typer.Option(3, "--count", help="How many.")) -> None:
        """The second command."""

    app(["--help"])


def numba_kernel() -> None:
    import rich  # noqa: F401
    import typer  # noqa: F401
    from numba import njit

    @njit(cache=True)
    def one() -> int:
        return 1

    one()


def scenario_libs() -> None:
    import numpy as np
    import rich  # noqa: F401
    import typer  # noqa: F401
    import yaml
    from pydantic import BaseModel, ConfigDict

    class Section(BaseModel):
        model_config = ConfigDict(extra="forbid")
        dt: float = 0.1
        poses: list[tuple[float, float, float]] = []

    section = Section.model_validate(yaml.safe_load("dt: 0.05\nposes: [[0, 0, 0]]\n"))
    np.asarray(section.poses).sum()


def run_libs() -> None:
    import io

    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.writer import Writer
    from rich.progress import Progress  # noqa: F401
    from rich.table import Table  # noqa: F401

    scenario_libs()
    with Writer(io.BytesIO()) as writer:
        writer.write_message(topic="/scene", message=SceneUpdate(), log_time=0, publish_time=0)


# the distributions behind formcli's built-in solvers (formcli.solvers.registry._BUILTIN)
_BACKENDS = (
    "formcli",
    "osqp",
    "proxsuite",
    "cvxpy",
    "daqp",
    "clarabel",
    "highspy",
    "scs",
    "piqp",
    "quadprog",
)


def plugin_table() -> None:
    from importlib.metadata import PackageNotFoundError, entry_points, version

    import typer  # noqa: F401
    from rich.console import Console
    from rich.table import Table

    table = Table(title="plugins")
    for column in ("name", "source", "version"):
        table.add_column(column)
    for ep in entry_points(group="formcli.solvers"):
        table.add_row(ep.name, "plugin", "?")
    for package in _BACKENDS:
        try:
            table.add_row(package, "builtin", version(package))
        except PackageNotFoundError:
            table.add_row(package, "builtin", "-")
    Console(markup=False, emoji=False).print(table)


if __name__ == "__main__":
    floors = {
        "typer-help": typer_help,
        "numba-kernel": numba_kernel,
        "scenario-libs": scenario_libs,
        "plugin-table": plugin_table,
        "run-libs": run_libs,
    }
    floors[sys.argv[1]]()
