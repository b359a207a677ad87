"""``formcli plot PATH``: a run log's figures (:mod:`formcli.log.plot`), or a sweep directory's
(:mod:`formcli.sweep.plot`) when PATH is a directory with ``results.parquet``."""

from pathlib import Path
from typing import Annotated

import typer

from formcli.sweep import RESULTS, is_sweep_dir
from formcli.terminal.console import fail, printable, require_parent


def plot_command(
    path: Annotated[
        Path,
        typer.Argument(
            metavar="LOG|DIR", help="MCAP log of `formcli run`, or a `formcli sweep` directory."
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Directory for the PNG files (created; its parent must exist); a sweep's "
            "default is DIR/plots.",
            show_default="LOG-STEM-plots/ beside LOG",
        ),
    ] = None,
    metric: Annotated[
        str | None,
        typer.Option(
            "--metric",
            help="Sweep directories: the results column of the map and the line.",
            show_default="formation_reached, the region of attraction",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace figures of the same names in the directory.")
    ] = False,
) -> None:
    """Draw a run log's figures (the paper's Figs. 2-6, formation errors, solver stats), or a
    sweep's: a map over two grid parameters, a line with quantile bands over one, histograms
    of sampled parameters."""
    try:
        sweep = is_sweep_dir(path)
        directory = not sweep and path.is_dir()
    except OSError:  # a name too long, say: the log plotter reports it
        sweep = directory = False
    if not sweep:
        if directory:
            raise fail(
                f"{path} is a directory without {RESULTS}; give an MCAP log written by "
                "`formcli run` or a directory written by `formcli sweep`"
            )
        if metric is not None:
            raise fail("--metric applies to sweep directories; a log's figures are fixed")
        from formcli.log import plot  # (numpy, matplotlib: when a log is plotted)

        plot.plot_command(path, out, force)
        return
    from formcli.log.files import OutputPathError
    from formcli.sweep.plot import DEFAULT_METRIC, SweepPlotError, plot_sweep

    if out is not None and out.exists() and not out.is_dir():
        raise fail(f"--out {out} is a file; give a directory for the figures")
    if out is not None and not out.exists():
        require_parent("--out", out)
    try:
        written = plot_sweep(path, out, metric or DEFAULT_METRIC, force)
    except (SweepPlotError, OutputPathError) as exc:
        raise fail(exc) from None
    except OSError as exc:
        raise fail(f"cannot draw the sweep {path} ({exc})") from None
    from formcli.terminal.console import console

    for file in written:
        console.print(printable(file), highlight=False)
