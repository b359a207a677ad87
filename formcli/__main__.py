"""The ``formcli`` command (``python -m formcli``): stop cleanly even while it starts.

Loading the command's modules (numpy, numba, the solvers ...) takes most of a second; a SIGINT
or SIGTERM then ends it with one line and exit code 128 + the signal number (130, 143), no
traceback. Once loaded, each command handles signals itself (``run``: stop at the end of a
step and finalise the log).
"""

from __future__ import annotations

import signal
import sys


def _stopped(signum: int, frame: object) -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):  # more signals while exiting are ignored
        signal.signal(sig, signal.SIG_IGN)
    name = signal.Signals(signum).name
    sys.stderr.write(f"formcli: stopped by {name} while starting; nothing was written\n")
    sys.stderr.flush()
    raise SystemExit(128 + signum)


def main() -> None:
    """Console-script entry point: load the CLI with start-up signal handlers, then run it."""
    previous = {sig: signal.signal(sig, _stopped) for sig in (signal.SIGINT, signal.SIGTERM)}
    from formcli.cli import app

    for sig, handler in previous.items():
        signal.signal(sig, handler)
    app()


if __name__ == "__main__":
    main()
