"""Ignore SIGINT in the fork server of a sweep's local cluster, and so in every worker it forks.

A terminal's Ctrl-C reaches the whole process group; the sweep's client, not each worker,
decides what it stops. The workers are forked by multiprocessing's fork server, which gives
each the SIGINT disposition it found when it started. This module is first on the fork
server's preload list (:func:`formcli.sweep.runner.start_fork_server`): imported there, it
ignores SIGINT before the server notes its dispositions, then unblocks it. The client starts
the server with SIGINT blocked (not ignored) in the starting thread, so that a Ctrl-C in the
server's first milliseconds waits, pending, and is discarded here, and one that reaches the
client meanwhile still reaches the sweep's handler. It is CPython's own way of starting its
resource tracker (bpo-33613).

Imported anywhere else (documentation tools, a test), it does nothing.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType

FORK_SERVER = "multiprocessing.forkserver"
"""The module whose ``main`` imports the preload list in the fork server."""


def imported_by_the_fork_server(module: FrameType) -> bool:
    """The module whose top-level frame is ``module`` is being imported by
    ``multiprocessing.forkserver.main`` itself, from its preload list: not by another module
    (a worker the server forked runs inside ``main`` too, and imports what its task needs)."""
    frame = module.f_back
    while frame is not None and frame.f_code.co_filename.startswith("<frozen importlib"):
        frame = frame.f_back
    return (
        frame is not None
        and frame.f_code.co_name == "main"
        and frame.f_globals.get("__name__") == FORK_SERVER
    )


def ignore_sigint() -> None:
    """Ignore SIGINT, then unblock it: one pending since the start is discarded, not raised."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


if imported_by_the_fork_server(sys._getframe()):
    ignore_sigint()
