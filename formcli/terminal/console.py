"""Terminal output shared by the CLI's commands: consoles, the user-error exit and the one
rule for output paths.

The two consoles (``console`` on stdout, ``err_console`` on stderr) are made on first use,
with ``rich.console`` (about 20 ms): ``formcli schema`` and a ``validate`` that finds nothing
print through ``typer.echo`` and never load it. Import them where they print (``from
formcli.terminal.console import console`` inside a function, or in a module that a command
imports when it runs), not at the top of a module that every command loads.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from formcli.errors import UserError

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


def fail(message: str | Exception, code: int = 2) -> typer.Exit:
    """Print ``message`` as one ``error:`` paragraph on stderr; return the Exit to raise.

    The message is escaped (:func:`printable`): a path or name in it with an ANSI escape or
    a newline cannot clear the screen or forge a line. An exception's message is its
    ``str()``; a :class:`~formcli.errors.UserError` keeps its own lines (a scenario's
    problems, one a line), each escaped."""
    from rich.text import Text

    # The message is plain text (it may quote a file or a plugin's error): no markup, no emoji.
    _consoles()["err_console"].print(
        Text.assemble(("error:", "bold red"), " ", _escaped_lines(message)),
        highlight=False,
        soft_wrap=True,
    )
    return typer.Exit(code)


def warn(message: str | Exception) -> None:
    """Print ``message`` as one ``warning:`` paragraph on stderr (plain text, no markup),
    escaped as :func:`fail` escapes it."""
    from rich.text import Text

    _consoles()["err_console"].print(
        Text.assemble(("warning:", "bold yellow"), " ", _escaped_lines(message)),
        highlight=False,
        soft_wrap=True,
    )


def _escaped_lines(message: str | Exception) -> str:
    lines = message.lines() if isinstance(message, UserError) else [str(message)]
    return "\n".join(printable(line) for line in lines)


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


def require_writable(flag: str, path: Path, directory: Path) -> None:
    """Fail (exit 2) unless files can be created in ``directory`` (the output ``path``'s, or
    the parent a new output directory is made in): its permissions, and a temporary file
    made and removed, since a read-only file system or a root-owned folder may allow what
    the bits say it does not, or the reverse. Checked before anything runs, so that a
    command never stops on a ``PermissionError`` after it started."""
    import tempfile

    if not os.access(directory, os.W_OK | os.X_OK):
        raise fail(f"{flag} {path}: the directory {directory} is not writable")
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".formcli-probe-"):
            pass
    except OSError as exc:
        raise fail(f"{flag} {path}: cannot create files in {directory} ({exc})") from None


#: errno values of a standard output that cannot take more (a full disk or device, a closed
#: pipe, an I/O error): the command's output is lost, which is said once on stderr.
_OUTPUT_ERRNOS = frozenset(
    getattr(errno, name)
    for name in ("ENOSPC", "EDQUOT", "EFBIG", "EIO", "EPIPE", "EBADF")
    if hasattr(errno, name)
)

OUTPUT_FAILED = 2
"""Exit code when standard output cannot be written (``> /dev/full``)."""


def run_guarded(run: Callable[[], object]) -> None:
    """Run a command line so that its output never ends in a traceback.

    Both streams escape what their encoding cannot write (``PYTHONIOENCODING=ascii``, a lone
    surrogate in a name) as ``\\xb7``, ``\\ud800``; a standard output that cannot be written
    (a full disk, ``/dev/full``, a closed pipe) ends the command with one line on stderr and
    exit code :data:`OUTPUT_FAILED`, what was still buffered discarded.
    """
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            reconfigure(errors="backslashreplace")
    try:
        try:
            run()
        finally:
            sys.stdout.flush()
    except OSError as exc:
        if exc.errno not in _OUTPUT_ERRNOS:
            raise
        _discard_stdout()
        with contextlib.suppress(OSError):
            sys.stderr.write(
                f"error: cannot write the output to standard output ({exc.strerror or exc}); "
                "what was not written is lost\n"
            )
            sys.stderr.flush()
        raise SystemExit(OUTPUT_FAILED) from None


def _discard_stdout() -> None:
    """Point standard output at the null device, so that the interpreter's last flush of
    what is still buffered does not fail again at exit."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)


def printable(text: object) -> str:
    """``text`` as one line safe for a terminal: control characters (ANSI escapes, newlines,
    carriage returns, C1 codes, line and paragraph separators) and lone surrogates shown as
    Python escapes (``\\x1b``, ``\\n``, ``\\ud800``), the rest as it is.

    User-given names (a scenario's ``name``, names read from a log, paths) go through it
    where they are printed: a name must not clear the screen or forge an ``error:`` line.
    """
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() or c == " " else _escaped(c) for c in text)


def _escaped(char: str) -> str:
    code = ord(char)
    if code < 0x100:
        return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(char, f"\\x{code:02x}")
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"
