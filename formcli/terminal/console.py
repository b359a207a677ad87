"""Terminal output shared by the CLI's commands: consoles, the user-error exit and the one
rule for output paths.

The two consoles (``console`` on stdout, ``err_console`` on stderr) are made on first use,
with ``rich.console`` (about 20 ms): ``formcli schema`` and a ``validate`` that finds nothing
print through ``typer.echo`` and never load it. Import them where they print (``from
formcli.terminal.console import console`` inside a function, or in a module that a command
imports when it runs), not at the top of a module that every command loads.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

if TYPE_CHECKING:  # (rich.progress: imported by the commands that show one)
    from rich.console import Console
    from rich.progress import Progress

    console: Console
    err_console: Console

# Nothing formcli prints is markup: scenario and robot names, paths, solver and plugin names
# and their errors come from users. Rich would read "[/]" or "[bold]" in them as markup (and
# fail on "[/]" after the run) and ":smile:" as an emoji, so both are off for every print,
# table cell, table title and progress description; styles are given as arguments instead.
_PLAIN = {"markup": False, "emoji": False}
_PIPE_WIDTH = 160  # pipes and CI logs without COLUMNS: wide enough for the full tables
_made: dict[str, Console] = {}  # "console", "err_console" once made
_fitted = False  # fit_width has run: consoles made later are sized the same way


def _consoles() -> dict[str, Console]:
    if not _made:
        from rich.console import Console

        _made["console"] = Console(**_PLAIN)
        _made["err_console"] = Console(stderr=True, **_PLAIN)
        if _fitted:
            _fit(_made.values())
    return _made


def __getattr__(name: str) -> Any:
    if name in ("console", "err_console"):
        return _consoles()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def fit_width() -> None:
    """Size both consoles for this command: ``COLUMNS`` when set, else the terminal's width,
    else (a pipe) 160 characters. Called when a command starts, so that ``COLUMNS`` set
    after import (a test's ``CliRunner(env=...)``) counts; consoles not made yet are sized
    when they are made."""
    global _fitted
    _fitted = True
    _fit(_made.values())


def _fit(consoles: Iterable[Console]) -> None:
    columns = os.environ.get("COLUMNS", "")
    for each in consoles:
        if columns.isdigit() and int(columns) > 0:
            each.width = int(columns)
        else:
            each.width = None if each.is_terminal else _PIPE_WIDTH  # type: ignore[assignment]


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print ``message`` as one ``error:`` paragraph on stderr; return the Exit to raise."""
    from rich.text import Text

    # The message is plain text (it may quote a file or a plugin's error): no markup, no emoji.
    _consoles()["err_console"].print(
        Text.assemble(("error:", "bold red"), " ", message), highlight=False, soft_wrap=True
    )
    return typer.Exit(code)


def warn(message: str) -> None:
    """Print ``message`` as one ``warning:`` paragraph on stderr (plain text, no markup)."""
    from rich.text import Text

    _consoles()["err_console"].print(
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
        console=_consoles()["err_console"],
        transient=True,
    )


def require_parent(flag: str, path: Path) -> None:
    """Fail (exit 2) unless ``path``'s parent directory exists: the one rule for output
    paths of every command.

    The directory an output goes into must exist: ``run --out a/b/run.mcap`` needs ``a/b/``;
    ``plot --out a/b/c`` and ``compare --out-dir a/b/c`` create ``c`` (the directory they are
    asked to fill) but need ``a/b/``. A mistyped path then fails before anything runs instead
    of growing a tree of directories.

    Parameters
    ----------
    flag : str
        The option that named ``path`` (``--out``), for the message.
    path : Path
        The output file, or the output directory to be created.
    """
    parent = path.expanduser().absolute().parent
    if not parent.exists():
        raise fail(
            f"{flag} {path}: the directory {parent} does not exist; create it first (formcli "
            "creates no missing parent directories)"
        )
    if not parent.is_dir():
        raise fail(f"{flag} {path}: {parent} is not a directory")
