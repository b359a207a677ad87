"""The ``formcli`` command (``python -m formcli``): stop cleanly even while it starts.

Loading a command's modules (numpy, numba, the solvers ... for ``run``) takes most of a
second; a SIGINT or SIGTERM then, or before a command installs its own handling, ends formcli
with one line and exit code 128 + the signal number (130, 143), no traceback. ``formcli run``
handles signals itself from its start (stop at the end of a step and finalise the log).
"""

from __future__ import annotations

import _thread
import os
import signal
import sys

_loaded = False  # the command line's modules are imported


def _stopped(signum: int, frame: object) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):  # more signals while exiting are ignored
        signal.signal(sig, signal.SIG_IGN)
    name = signal.Signals(signum).name
    where = "" if _loaded else " while starting; nothing was written"
    sys.stderr.write(f"formcli: stopped by {name}{where}\n")
    sys.stderr.flush()
    if not _loaded:
        # Nothing is written yet and the modules are half loaded: leave now. A SystemExit
        # raised here can be swallowed by the import machinery ("Exception ignored in
        # _get_module_lock"), and the command then ran and exited 0.
        os._exit(128 + signum)
    from formcli.terminal.signals import stopped_while_starting

    stopped_while_starting(128 + signum)  # (the code stands if the exit is swallowed)
    _raise_stop(signum)


def _raise_stop(signum: int, frame: object = None) -> None:
    """Raise the start-up stop's ``SystemExit`` (the signal is said already); if it is
    swallowed (:func:`_swallowed`) it is raised again from here."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise SystemExit(128 + signum)


def _swallowed(unraisable: sys.UnraisableHookArgs) -> None:
    """``sys.unraisablehook`` while formcli starts: a stop raised where CPython cannot
    propagate it (a weak reference's callback of the import machinery, ``_get_module_lock``;
    a ``__del__``) is raised again once the main thread is out of there, not printed as
    "Exception ignored ... SystemExit: 130" while the command goes on. A helper thread asks
    for it (``interrupt_main``: SIGINT's handler, :func:`_raise_stop`, runs in the main
    thread at its next line); should that land in such a callback again, this repeats."""
    from formcli.terminal.signals import start_up_code

    code = start_up_code()
    exc = unraisable.exc_value
    if code is None or not isinstance(exc, SystemExit) or exc.code != code:
        _unraisable_default(unraisable)
        return
    signal.signal(signal.SIGINT, lambda signum, frame: _raise_stop(code - 128))
    _thread.start_new_thread(_thread.interrupt_main, ())


_unraisable_default = sys.unraisablehook


def install_start_up_handlers() -> None:
    """SIGINT and SIGTERM stop formcli cleanly from now on (:func:`_stopped`), and a stop
    that CPython swallows is raised again (:func:`_swallowed`)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stopped)
    sys.unraisablehook = _swallowed


def main() -> None:
    """Console-script entry point: the CLI under start-up signal handlers."""
    global _loaded
    install_start_up_handlers()
    from formcli.cli.main import app
    from formcli.terminal.console import run_guarded
    from formcli.terminal.signals import run_app

    _loaded = True
    run_guarded(lambda: run_app(app))


if __name__ == "__main__":
    main()
