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


class StopSignals:
    """SIGINT and SIGTERM: the first asks to stop (``signum`` is set), a second one stops at
    once (``KeyboardInterrupt``). Installed in the main thread only."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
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
    command's exit goes on (an interrupt that escapes the command still kills as Python's).
    """
    try:
        app()
    except SystemExit:
        exec("pass")  # noqa: S102 - clears CPython's caught-interrupt flag (see above)
        raise
    exec("pass")  # noqa: S102
