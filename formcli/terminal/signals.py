"""Catching SIGINT and SIGTERM around a long command (``run``, ``sweep``).

:class:`StopSignals` installs one handler for both signals on entry (main thread only) and
puts the previous handlers back on exit; a command's subclass decides in :meth:`_handle`
what a signal does (by default: the first sets ``signum``, a second raises
``KeyboardInterrupt``). The exit code of a stopped command is 128 + the signal number.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from typing import Any

_stopped_while_starting: int | None = None  # the exit code of a start-up signal (__main__)


def stopped_while_starting(code: int) -> None:
    """Note that a signal came while formcli started (``__main__``'s handler): its exit
    ``code`` stands even if the ``SystemExit`` raised for it is swallowed (CPython ignores
    an exception raised in some callbacks of the import machinery, ``_get_module_lock``, and
    the command went on to exit 0)."""
    global _stopped_while_starting
    _stopped_while_starting = _stopped_while_starting or code


def interrupted(exc: object) -> bool:
    """Whether ``exc`` is a ``KeyboardInterrupt`` or an error raised because of one (never a
    ``SystemExit``: an exit decided while an interrupt was handled stands).

    A signal handler raises where the main thread happens to be, and some code turns what it
    raised into another error: an interrupt during a class's creation comes back as
    ``RuntimeError: Error calling __set_name__`` (dataclasses, while ``rich.progress`` loads),
    and an import machinery or library may wrap it likewise. The chain is followed as a
    traceback shows it: ``__cause__``, else ``__context__`` unless suppressed (``raise ...
    from None``).
    """
    if not isinstance(exc, BaseException) or isinstance(exc, SystemExit):
        return False
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or (None if exc.__suppress_context__ else exc.__context__)
    return False


def start_up_code() -> int | None:
    """The exit code of a start-up signal (:func:`stopped_while_starting`), or None."""
    return _stopped_while_starting


def exit_if_stopped_while_starting() -> None:
    """Raise ``SystemExit`` with the code of a start-up signal, if one came."""
    if _stopped_while_starting is not None:
        raise SystemExit(_stopped_while_starting)


class StopSignals:
    """SIGINT and SIGTERM: the first asks to stop (``signum`` is set), a second one stops at
    once (``KeyboardInterrupt``). Installed in the main thread only."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        exit_if_stopped_while_starting()  # (a swallowed start-up stop: never run the command)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.getsignal(sig)
                signal.signal(sig, self._handle)
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self._restore()

    def _restore(self, ignore: bool = False) -> None:
        """The previous handlers back; ``ignore``: ignore both signals instead (a command
        ending because of a signal must not be killed by another while the process exits)."""
        for sig, handler in self._previous.items():
            signal.signal(sig, signal.SIG_IGN if ignore else handler)
        self._previous.clear()

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    @property
    def name(self) -> str:
        """``"SIGINT"``, ``"SIGTERM"``, or "" when no signal came."""
        return "" if self.signum is None else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal number: 130 for SIGINT, 143 for SIGTERM (0: no signal)."""
        return 0 if self.signum is None else 128 + self.signum


def run_app(app: Callable[[], object]) -> None:
    """Run a command line ``app`` so that it ends with its own exit code.

    CPython remembers a ``KeyboardInterrupt`` that passed through code run by ``exec`` of a
    string (dataclasses, numba and pydantic build code that way while modules load) even
    when it was caught, and a process started with ``python -m`` then kills itself with
    SIGINT at exit instead of returning the exit code (exit -2 for a caller, not 130). The
    flag is cleared by the next such ``exec`` that ends normally, so one runs before the
    command's exit goes on.

    An interrupt that escapes the command (a command without its own handling, or one that
    came after the command's handling ended) is one line and exit 130, never death by the
    signal; once the command is over, SIGINT and SIGTERM are ignored while the process
    exits, so its exit code stands. A start-up signal whose ``SystemExit`` was swallowed
    (:func:`stopped_while_starting`) still ends with its code, never 0.
    """
    try:
        try:
            app()
        except BaseException as exc:  # (also an interrupt another error wrapped: interrupted())
            if not interrupted(exc):
                raise
            import sys

            sys.stderr.write("formcli: stopped by SIGINT\n")
            raise SystemExit(130) from None
    except SystemExit as exc:
        _ignore_signals()
        exec("pass")  # noqa: S102 - clears CPython's caught-interrupt flag (see above)
        if _stopped_while_starting is not None and exc.code in (0, None):
            raise SystemExit(_stopped_while_starting) from None
        raise
    _ignore_signals()
    exec("pass")  # noqa: S102
    exit_if_stopped_while_starting()


def _ignore_signals() -> None:
    """SIGINT and SIGTERM ignored from now on (main thread only): the command is over."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
