"""Where a run log is written and how it is published: the rules that keep other files safe.

One log, two names: the target ``NAME`` and, while the run is written, ``.NAME.partial`` in the
same directory. Nothing else is created, replaced or removed.

- **Never through a link.** The partial file is created with ``O_CREAT | O_EXCL |
  O_NOFOLLOW``: an existing file, a symbolic link or a dangling link at its name is never
  opened, written or followed. A target that is a symbolic link is refused (even with
  ``--force``); publishing renames the partial file onto the target name, and a rename never
  writes through a link.
- **One run per log.** The writer holds an exclusive ``flock`` on its partial file from its
  creation until the log is published or abandoned. A second run on the same ``--out`` finds
  the lock and refuses with exit 2, with or without ``--force``; a partial file whose lock is
  free was left by a run that ended (killed, crashed) and is replaced with ``--force`` only.
- **Nothing replaced without ``--force``.** Without it an existing target or partial file is
  refused before anything runs, and publishing uses a hard link (``link`` + ``unlink``) that
  fails instead of replacing a target created meanwhile.
- **Names fit.** The partial name is the target's plus ``PARTIAL_EXTRA`` (9) bytes, so a
  target name may be at most ``NAME_MAX - 9`` bytes (246 on Linux filesystems).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import stat
from pathlib import Path

PARTIAL_PREFIX = "."
PARTIAL_SUFFIX = ".partial"
PARTIAL_EXTRA = len(PARTIAL_PREFIX) + len(PARTIAL_SUFFIX)
"""Bytes the partial file's name adds to the target's."""

_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
_CREATE |= getattr(os, "O_CLOEXEC", 0)
_PROBE = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
_PROBE |= getattr(os, "O_CLOEXEC", 0)


class OutputPathError(OSError):
    """The log cannot be written at this path; ``str()`` says why and what to do."""


class OutputExists(OutputPathError, FileExistsError):
    """The target or its partial file exists and may not be replaced."""


class OutputBusy(OutputPathError, BlockingIOError):
    """Another run holds the lock of the partial file: it is writing this log now."""


def partial_path(path: Path) -> Path:
    """Temporary path ``.<name>.partial`` beside ``path`` used while the run is written."""
    return path.with_name(f"{PARTIAL_PREFIX}{path.name}{PARTIAL_SUFFIX}")


def name_max(directory: Path) -> int:
    """Longest file name (bytes) in ``directory``; 255 when the system does not say."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    return 255


def check_name(path: Path, flag: str = "--out") -> None:
    """Refuse a target whose partial file's name would be too long for its directory.

    Raises
    ------
    OutputPathError
        The name is longer than ``NAME_MAX - PARTIAL_EXTRA`` bytes.
    """
    directory = path.parent if path.parent.is_dir() else Path(".")
    size = len(os.fsencode(path.name))
    limit = name_max(directory) - PARTIAL_EXTRA
    if size > limit:
        raise OutputPathError(
            f"{flag} {path.name[:40]}...: the file name is {size} bytes; at most {limit} fit "
            f"(the log is written as .NAME.partial first and names are limited to "
            f"{limit + PARTIAL_EXTRA} bytes); choose a shorter name"
        )


def _is_locked(path: Path) -> bool | None:
    """Whether another process holds the lock of the file at ``path``; None when ``path`` is
    not a regular file that can be opened (missing, a link, a directory ...)."""
    try:
        fd = os.open(path, _PROBE)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        return False
    finally:
        os.close(fd)


def check_partial(path: Path, force: bool, flag: str = "--out") -> None:
    """Refuse when the partial file of target ``path`` is in use, or exists without ``force``.

    Raises
    ------
    OutputBusy
        Another run is writing it (it holds the lock), whatever ``force`` says.
    OutputExists
        It exists (a file or a link) and ``force`` is false.
    """
    partial = partial_path(path)
    if not os.path.lexists(partial):
        return
    if _is_locked(partial):
        raise OutputBusy(
            f"{flag} {path}: another formcli run is writing this log now ({partial} is locked); "
            "wait for it to finish or choose another --out"
        )
    if not force:
        raise OutputExists(
            f"{partial} exists: the unfinished log of a run that was killed or is still "
            f"running (`formcli inspect {partial}` reads it); remove it, or pass --force to "
            "replace it"
        )


def check_target(path: Path, force: bool, flag: str = "--out") -> None:
    """Refuse a target that is a directory or a link, or that exists without ``force``.

    Raises
    ------
    OutputPathError
        A directory, a symbolic link or another non-regular file.
    OutputExists
        A regular file and ``force`` is false.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputPathError(f"{flag} {path}: cannot check the path ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise OutputPathError(
            f"{flag} {path} is a directory; give a file name such as {path / 'run.mcap'}"
        )
    if stat.S_ISLNK(st.st_mode):
        raise OutputPathError(
            f"{flag} {path} is a symbolic link; formcli never writes through links: remove the "
            "link or choose another name"
        )
    if not stat.S_ISREG(st.st_mode):
        raise OutputPathError(
            f"{flag} {path} exists and is not a regular file; formcli replaces files only"
        )
    if not force:
        raise OutputExists(f"{path} exists; pass --force to overwrite it or choose {flag} PATH")


def check_output(path: Path, force: bool, flag: str = "--out") -> None:
    """Every check of a log's target before anything runs: name length, target, partial."""
    check_name(path, flag)
    check_target(path, force, flag)
    check_partial(path, force, flag)


def create_partial(path: Path, force: bool) -> tuple[int, Path]:
    """Create and lock the partial file of target ``path``; returns its descriptor and path.

    The file is created exclusively and never through a link. With ``force`` a partial file
    left by an ended run (its lock free) is removed first (a link: the link itself, never
    its target); one another run holds is never touched.

    Raises
    ------
    OutputBusy, OutputExists
        As :func:`check_partial`.
    OSError
        The file cannot be created (permissions, disk full, name too long ...).
    """
    partial = partial_path(path)
    for _ in range(3):  # a race with another run: at most a few rounds, then report it
        check_partial(path, force)
        if os.path.lexists(partial):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(partial)  # unlink never follows a link
        try:
            fd = os.open(partial, _CREATE, 0o644)
        except FileExistsError:
            continue  # created by another run since the check: check again
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if os.lstat(partial).st_ino != os.fstat(fd).st_ino:  # replaced before the lock
                raise BlockingIOError(errno.EWOULDBLOCK, "replaced")
        except (BlockingIOError, FileNotFoundError):
            os.close(fd)
            continue
        except BaseException:
            os.close(fd)
            raise
        return fd, partial
    raise OutputBusy(
        f"--out {path}: another formcli run is writing this log now; wait for it to finish or "
        "choose another --out"
    )


def publish(fd: int, partial: Path, path: Path, force: bool) -> None:
    """Give the finished partial file (open as ``fd``, locked) its target name ``path``.

    With ``force`` the target is replaced atomically (``rename``; a link at the target is
    replaced itself, its target untouched). Without it the target must still be absent: a
    hard link is made and the partial name removed, so a file created meanwhile is kept.

    Raises
    ------
    OutputExists
        Without ``force``, the target appeared while the run went (the log stays as
        ``partial``).
    OutputPathError
        The partial name no longer names the file written (it was replaced meanwhile).
    """
    if os.lstat(partial).st_ino != os.fstat(fd).st_ino:
        raise OutputPathError(f"{partial} was replaced while the run was written; the log is lost")
    if force:
        os.replace(partial, path)
        return
    try:
        os.link(partial, path, follow_symlinks=False)
    except FileExistsError:
        raise OutputExists(
            f"{path} was created by someone else while the run went; the finished log is kept "
            f"as {partial}"
        ) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.EMLINK, errno.ENOSYS):
            raise
        if os.path.lexists(path):  # no hard links here (FAT, some network filesystems)
            raise OutputExists(
                f"{path} was created by someone else while the run went; the finished log is "
                f"kept as {partial}"
            ) from None
        os.replace(partial, path)
        return
    os.unlink(partial)
