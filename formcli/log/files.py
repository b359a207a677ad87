"""Where every output file is written and how it is published: the rules that keep other
files safe. Every writer uses them: run logs (``run``, ``compare --out-dir``, the API), the
figures of ``plot`` and ``compare``, a sweep's results, its copy of the sweep file and its
case logs (:class:`OutputFile`, :func:`write_output`), and the directories they go into
(:func:`output_dir`, :func:`lock_dir`).

One output, two names: the target ``NAME`` and, while it is written, ``.NAME.partial`` in the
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
- **Never another output's partial file.** A target named ``.NAME.partial``, or a file
  another formcli process holds the lock of, is refused, with or without ``--force``.
- **Directories too.** An output directory that is a symbolic link is refused
  (:func:`output_dir`); a directory a command fills as a whole (a sweep's ``DIR``) is locked
  with ``flock`` on the directory itself while the command writes it (:func:`lock_dir`).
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


def is_partial_name(path: Path) -> bool:
    """Whether ``path`` is named as the partial file of another output (``.NAME.partial``)."""
    name = path.name
    return (
        name.startswith(PARTIAL_PREFIX)
        and name.endswith(PARTIAL_SUFFIX)
        and len(name) > PARTIAL_EXTRA
    )


def check_partial(path: Path, force: bool, flag: str = "--out", what: str = "log") -> None:
    """Refuse when the partial file of target ``path`` is in use, or exists without ``force``.

    Parameters
    ----------
    what : str
        What the output is, for the messages (``log``, ``figure``, ``results file``).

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
            f"{flag} {path}: another formcli run is writing this {what} now ({partial} is "
            f"locked); wait for it to finish or choose another {flag}"
        )
    if not force:
        reads = f" (`formcli inspect {partial}` reads it)" if what == "log" else ""
        raise OutputExists(
            f"{partial} exists: the unfinished {what} of a run that was killed or is still "
            f"running{reads}; remove it, or pass --force to replace it"
        )


def check_target(path: Path, force: bool, flag: str = "--out", what: str = "log") -> None:
    """Refuse a target that is a directory, a link, another output's partial file or a file
    another formcli process is writing, or that exists without ``force``.

    Raises
    ------
    OutputPathError
        A directory, a symbolic link, another non-regular file, or a name ``.NAME.partial``.
    OutputBusy
        A file whose lock another formcli process holds (whatever ``force`` says).
    OutputExists
        A regular file and ``force`` is false.
    """
    if is_partial_name(path):
        owner = path.with_name(path.name[len(PARTIAL_PREFIX) : -len(PARTIAL_SUFFIX)])
        raise OutputPathError(
            f"{flag} {path} is named as the unfinished file of {owner} (.NAME.partial), which "
            "formcli writes while a run goes; formcli never writes to another output's partial "
            "file, with or without --force: choose another name"
        )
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
    if _is_locked(path):
        raise OutputBusy(
            f"{flag} {path}: another formcli process is writing this file now (it holds its "
            f"lock); wait for it to finish or choose another {flag}"
        )
    if not force:
        raise OutputExists(f"{path} exists; pass --force to overwrite it or choose {flag} PATH")


def check_output(path: Path, force: bool, flag: str = "--out", what: str = "log") -> None:
    """Every check of an output's target before anything runs: name length, target, partial."""
    check_name(path, flag)
    check_target(path, force, flag, what)
    check_partial(path, force, flag, what)


def create_partial(
    path: Path, force: bool, flag: str = "--out", what: str = "log"
) -> tuple[int, Path]:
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
        check_partial(path, force, flag, what)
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
        f"{flag} {path}: another formcli run is writing this {what} now; wait for it to finish "
        f"or choose another {flag}"
    )


def publish(fd: int, partial: Path, path: Path, force: bool) -> None:
    """Give the finished partial file (open as ``fd``, locked) its target name ``path``.

    With ``force`` the target is replaced atomically (``rename``; a link at the target is
    replaced itself, its target untouched), unless another formcli process holds the
    target's lock. Without it the target must still be absent: a hard link is made and the
    partial name removed, so a file created meanwhile is kept.

    Raises
    ------
    OutputExists
        Without ``force``, the target appeared while the run went (the output stays as
        ``partial``).
    OutputBusy
        With ``force``, another formcli process holds the lock of the file now at the target
        name (the output stays as ``partial``).
    OutputPathError
        The partial name no longer names the file written (it was replaced meanwhile).
    """
    if os.lstat(partial).st_ino != os.fstat(fd).st_ino:
        raise OutputPathError(f"{partial} was replaced while the run was written; the log is lost")
    if force:
        if _is_locked(path):
            raise OutputBusy(
                f"{path} is being written by another formcli process; the finished output is "
                f"kept as {partial}"
            )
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


class OutputFile:
    """One output file under the rules of this module, for writers that are not run logs.

    Checks the target (:func:`check_output`), creates and locks ``.NAME.partial``; the
    writer writes :attr:`file`; :meth:`publish` syncs it and gives it the target name
    (:func:`publish`); :meth:`discard` removes the partial file. As a context manager it
    publishes when the block ends normally and discards on an exception.

    Parameters
    ----------
    path : Path
        The target file.
    force : bool
        Replace an existing target and a partial file left by an ended run.
    flag : str
        The option that named the output (``--out``, ``--out-dir``), for the messages.
    what : str
        What the output is (``figure``, ``results file``), for the messages.

    Raises
    ------
    OutputPathError, OutputExists, OutputBusy
        As :func:`check_output`; nothing was created.
    OSError
        The partial file cannot be created.
    """

    def __init__(self, path: Path, force: bool, flag: str = "--out", what: str = "file") -> None:
        self.path = Path(path)
        self.force = force
        self.flag = flag
        check_output(self.path, force, flag, what)
        self._fd, self.partial = create_partial(self.path, force, flag, what)
        self.file = os.fdopen(self._fd, "wb", closefd=False)
        self.published: Path | None = None
        self._done = False

    def publish(self) -> Path:
        """Flush, ``fsync`` and publish the file under its target name; returns it."""
        if self._done:
            raise RuntimeError(f"{self.path} is already published or discarded")
        try:
            self.file.flush()
            os.fsync(self._fd)
            publish(self._fd, self.partial, self.path, self.force)
        except BaseException:
            self.discard()
            raise
        self._close()
        self.published = self.path
        return self.path

    def discard(self) -> None:
        """Close and remove the partial file (when it is still the one written)."""
        if self._done:
            return
        with contextlib.suppress(OSError):
            if os.lstat(self.partial).st_ino == os.fstat(self._fd).st_ino:
                os.unlink(self.partial)
        self._close()

    def _close(self) -> None:
        self._done = True
        with contextlib.suppress(OSError, ValueError):
            self.file.close()
        with contextlib.suppress(OSError):
            os.close(self._fd)  # (the lock goes with it)

    def __enter__(self) -> OutputFile:
        return self

    def __exit__(self, exc_type: object, exc: BaseException | None, tb: object) -> None:
        if exc is None and not self._done:
            self.publish()
        else:
            self.discard()


def write_output(
    path: Path, data: bytes, force: bool, flag: str = "--out", what: str = "file"
) -> Path:
    """Write ``data`` to ``path`` under the rules of this module (:class:`OutputFile`)."""
    with OutputFile(path, force, flag, what) as out:
        out.file.write(data)
    return path


_DIR_OPEN = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0)
_DIR_OPEN |= getattr(os, "O_CLOEXEC", 0)


def output_dir(path: Path, flag: str = "--out", what: str = "figures") -> Path:
    """The directory ``path`` for outputs, created when missing (its parent must exist);
    never a link.

    Raises
    ------
    OutputPathError
        ``path`` is a symbolic link or not a directory, its parent does not exist, or it
        cannot be created.
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputPathError(f"{flag} {path}: cannot use it ({exc.strerror})") from None
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputPathError(
            f"{flag} {path} is a symbolic link; formcli never writes through links: give the "
            "directory itself"
        )
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{flag} {path} is a file; give a directory for the {what}")
    if st is None:
        parent = path.expanduser().absolute().parent
        if not parent.is_dir():
            raise OutputPathError(
                f"{flag} {path}: the directory {parent} does not exist; create it first "
                "(formcli creates no missing parent directories)"
            )
        try:
            path.mkdir()
        except FileExistsError:
            return output_dir(path, flag, what)  # made meanwhile: check what it is
        except OSError as exc:
            raise OutputPathError(
                f"{flag} {path}: cannot create the directory ({exc.strerror})"
            ) from None
    return path


def lock_dir(path: Path, flag: str = "--out", what: str = "sweep") -> int:
    """Lock the directory ``path`` (``flock``, exclusive) for one formcli process; returns
    the descriptor that holds the lock (``os.close`` releases it).

    Raises
    ------
    OutputBusy
        Another formcli process holds it.
    OutputPathError
        ``path`` is not a directory, or a link.
    """
    try:
        fd = os.open(path, _DIR_OPEN)
    except OSError as exc:
        raise OutputPathError(
            f"{flag} {path}: cannot open the directory ({exc.strerror}); formcli never writes "
            "through links"
        ) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OutputBusy(
            f"{flag} {path}: another formcli {what} is writing this directory now; wait for it "
            f"to finish or choose another {flag}"
        ) from None
    return fd


def dir_is_locked(path: Path) -> bool:
    """Whether another process holds the lock of the directory ``path`` (:func:`lock_dir`)."""
    try:
        fd = os.open(path, _DIR_OPEN)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False
