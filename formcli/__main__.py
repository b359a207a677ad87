"""The ``formcli`` command (``python -m formcli``): stop cleanly even while it starts.

Loading a command's modules (numpy, numba, the solvers ... for ``run``) takes most of a
second; a SIGINT or SIGTERM then, or before a command installs its own handling, ends formcli
with one line and exit code 128 + the signal number (130, 143), no traceback. ``formcli run``
handles signals itself from its start (stop at the end of a step and finalise the log).
"""

from __future__ import annotations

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
    raise SystemExit(128 + signum)


def main() -> None:
    """Console-script entry point: the CLI under start-up signal handlers."""
    global _loaded
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stopped)
    from formcli.cli.main import app
    from formcli.terminal.signals import run_app

    _loaded = True
    run_app(app)


if __name__ == "__main__":
    main()
