"""``formcli layout LOG_OR_SCENARIO [--out FILE]``: the Foxglove layout of a run's robots
(:mod:`formcli.log.foxglove_layout`), printed or written to a file."""

from pathlib import Path
from typing import Annotated

import typer

from formcli.errors import UserError
from formcli.terminal.console import fail, printable, require_parent


def layout_command(
    source: Annotated[
        Path,
        typer.Argument(
            metavar="LOG_OR_SCENARIO",
            help="A run log (.mcap) or a scenario file (YAML) that names the robots.",
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Layout file to write (its directory must exist).",
            show_default="print to stdout",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing --out.")] = False,
) -> None:
    """Write a Foxglove layout for the run's robots: 3D view, Figs. 3-6, formation error,
    solver statistics and events; import it in Foxglove or Lichtblick (docs/FOXGLOVE.md)."""
    from formcli.log.files import OutputPathError
    from formcli.log.foxglove_layout import layout_text, source_of, write_layout
    from formcli.log.reader import LogError, log_path_problem

    if source.suffix == ".mcap":
        problem = log_path_problem(source)
        if problem is not None:
            raise fail(problem)
    try:
        _, robots, fleet = source_of(source)
    except (UserError, LogError) as exc:
        raise fail(exc) from None
    text = layout_text(robots, fleet)
    if out is None:
        typer.echo(text, nl=False)
        return
    require_parent("--out", out)
    try:
        write_layout(out, text, force)
    except OutputPathError as exc:
        raise fail(exc) from None
    except OSError as exc:
        raise fail(f"--out {out}: cannot write the layout ({exc})") from None
    typer.echo(f"{printable(out)}: layout for {len(robots)} robots")
