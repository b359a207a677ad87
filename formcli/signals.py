"""Catching SIGINT and SIGTERM around a long command (``run``, ``sweep``).

:class:`StopSignals` installs one handler for both signals on entry (main thread only) and
puts the previous handlers back on exit; a command's subclass decides in :meth:`_handle`
what a signal does (by default: the first sets ``signum``, a second raises
``KeyboardInterrupt``). The exit code of a stopped command is 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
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


#: Exit codes of a command stopped by SIGINT or SIGTERM (128 + the signal number).
SIGNAL_EXIT_CODES = (128 + signal.SIGINT, 128 + signal.SIGTERM)


def run_app(app: Callable[[], object]) -> None:
    """Run a command line ``app``; a command stopped by a signal exits with its code.

    CPython remembers a ``KeyboardInterrupt`` that passed through code run by ``exec`` of a
    string (dataclasses, numba and pydantic build code that way while modules load) even
    when it was caught, and a process started with ``python -m`` then kills itself with
    SIGINT at exit instead of returning the exit code (exit -2 for a caller, not 130). A
    command stopped by a signal has finalised or discarded its log by the time its exit code
    is known, so it leaves through ``os._exit`` with that code, its output flushed.
    """
    try:
        app()
    except SystemExit as exc:
        if exc.code in SIGNAL_EXIT_CODES:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            os._exit(int(exc.code))
        raise
