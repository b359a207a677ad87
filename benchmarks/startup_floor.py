"""Floors of the start-up ratios (``bench_speed.py`` section 2): what a command cannot go
below with the libraries it needs, timed as whole processes beside formcli's commands.

    python benchmarks/startup_floor.py typer-help     # a two-command typer app's --help
    python benchmarks/startup_floor.py numba-kernel   # typer, rich, numba, one cached kernel

``typer-help`` is typer's rich help alone (``typer.rich_utils`` imports ``rich.markdown``,
markdown-it and pygments for every ``--help``; formcli's help defers them,
``formcli/rich_help.py``, so it can go below this floor). ``numba-kernel`` is the least any command
that runs the model pays: numba's import, then, at the first kernel loaded from the cache,
numba's registries (which import ``scipy.linalg`` to find BLAS).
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


if __name__ == "__main__":
    {"typer-help": typer_help, "numba-kernel": numba_kernel}[sys.argv[1]]()
