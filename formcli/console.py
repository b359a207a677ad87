"""Terminal output shared by the CLI's commands: consoles and the user-error exit."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.text import Text

console = Console()
if not console.is_terminal:  # pipes and CI logs: keep a table on one line per robot
    console = Console(width=140)
err_console = Console(stderr=True)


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
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    )
