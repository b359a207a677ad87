"""Terminal output shared by the CLI's commands: consoles and the user-error exit."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.text import Text

if TYPE_CHECKING:  # (rich.progress: imported by the commands that show one)
    from rich.progress import Progress

# Nothing formcli prints is markup: scenario and robot names, paths, solver and plugin names
# and their errors come from users. Rich would read "[/]" or "[bold]" in them as markup (and
# fail on "[/]" after the run) and ":smile:" as an emoji, so both are off for every print,
# table cell, table title and progress description; styles are given as arguments instead.
_PLAIN = {"markup": False, "emoji": False}
console = Console(**_PLAIN)
err_console = Console(stderr=True, **_PLAIN)
_PIPE_WIDTH = 160  # pipes and CI logs without COLUMNS: wide enough for the full tables


def fit_width() -> None:
    """Size both consoles for this command: ``COLUMNS`` when set, else the terminal's width,
    else (a pipe) 160 characters. Called when a command starts, so that ``COLUMNS`` set
    after import (a test's ``CliRunner(env=...)``) counts."""
    columns = os.environ.get("COLUMNS", "")
    for each in (console, err_console):
        if columns.isdigit() and int(columns) > 0:
            each.width = int(columns)
        else:
            each.width = None if each.is_terminal else _PIPE_WIDTH  # type: ignore[assignment]


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``message`` as one ``error:`` paragraph on stderr; return the Exit to raise."""
    # The message is plain text (it may quote a file or a plugin's error): no markup, no emoji.
    err_console.print(
        Text.assemble(("error:", "bold red"), " ", message), highlight=False, soft_wrap=True
    )
    return typer.Exit(code)


def warn(message: str) -> None:
    """Print ``message`` as one ``warning:`` paragraph on stderr (plain text, no markup)."""
    err_console.print(
        Text.assemble(("warning:", "bold yellow"), " ", message), highlight=False, soft_wrap=True
    )


def progress_bar() -> Progress:
    """The progress bar of long commands: on stderr, gone when done (stdout stays clean)."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}", style="bold", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    )
