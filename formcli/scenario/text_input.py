"""Read a text file with a bound: regular files only, never more than a limit.

A scenario path may name anything: ``/dev/zero`` (endless), a FIFO (``open`` blocks until a
writer comes), a directory, a file of gigabytes. :func:`read_text` opens without blocking,
looks at what it opened (``fstat``, so the check and the read concern the same file), and
reads at most ``limit + 1`` bytes.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from formcli.scenario.limits import MAX_FILE_BYTES


class InputFileError(ValueError):
    """The path cannot be read as a text file of at most the limit; ``str()`` says why."""


_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def read_text(path: str | Path, limit: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``, of at most ``limit`` bytes.

    Raises
    ------
    FileNotFoundError
        Nothing is at ``path``.
    InputFileError
        ``path`` is not a regular file (a directory, device, FIFO or socket), is larger than
        ``limit`` bytes, cannot be opened or read, or is not UTF-8 text.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise InputFileError(f"cannot be opened ({exc.strerror or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise InputFileError(
                f"cannot be read: it is {_kind(mode)}, not a regular file (formcli reads "
                "scenario files only)"
            )
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, min(1 << 16, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise InputFileError(f"cannot be read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if size > limit:
        raise InputFileError(
            f"is larger than {limit:,} bytes, the limit for scenario files (a scenario is a "
            "few kilobytes)"
        )
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"is not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start})"
        ) from None
