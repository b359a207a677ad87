"""The one rule for output paths of every command.

The directory an output goes into must exist: ``run --out a/b/run.mcap`` needs ``a/b/``;
``plot --out a/b/c`` and ``compare --out-dir a/b/c`` create ``c`` (the directory they are
asked to fill) but need ``a/b/``. A mistyped path then fails before anything runs instead of
growing a tree of directories.
"""

from __future__ import annotations

from pathlib import Path

from .console import fail


def require_parent(flag: str, path: Path) -> None:
    """Fail (exit 2) unless ``path``'s parent directory exists.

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
