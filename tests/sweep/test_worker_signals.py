"""The sweep's workers ignore SIGINT, and a Ctrl-C while their fork server starts is not lost.

A terminal's Ctrl-C reaches the sweep's whole process group. The workers (forked by
multiprocessing's fork server) must ignore it, so that the client decides what it stops; the
client itself must never ignore it, not even for the server's first milliseconds (that lost a
Ctrl-C: the sweep ran to its end and exited 0, about one run in seven of
``test_interrupt.py``'s start test).
"""

from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from formcli.sweep import worker_signals

pytestmark = pytest.mark.skipif(
    not hasattr(signal, "pthread_sigmask") or sys.platform == "win32",
    reason="signal masks and a fork server are POSIX",
)

#: A fresh interpreter (its own fork server): start the server as a sweep does, send it a
#: SIGINT at once (before its preload list, which imports Dask, has run), then fork a worker
#: through it and print what each process does with SIGINT.
FORK_SERVER_SCRIPT = textwrap.dedent(
    """
    import multiprocessing.forkserver, os, signal
    import dask
    from distributed.utils import get_mp_context
    from formcli.sweep.runner import LOCAL_WORKER_CONFIG, start_fork_server

    def report():
        print("worker", signal.getsignal(signal.SIGINT) == signal.SIG_IGN, flush=True)

    if __name__ == "__main__":
        # Python's own handler, as a terminal starts it: a process started from a background
        # job of a non-interactive shell inherits SIGINT ignored, and Python then keeps that
        signal.signal(signal.SIGINT, signal.default_int_handler)
        dask.config.set(LOCAL_WORKER_CONFIG)  # (as the sweep's local cluster)
        start_fork_server()
        os.kill(multiprocessing.forkserver._forkserver._forkserver_pid, signal.SIGINT)
        print("client", signal.getsignal(signal.SIGINT) is signal.default_int_handler)
        print("client blocks", signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))
        worker = get_mp_context().Process(target=report)
        worker.start()
        worker.join(60)
        print("worker exit", worker.exitcode, flush=True)
    """
)


def test_workers_ignore_sigint_and_the_fork_server_survives_an_early_one(tmp_path):
    """The worker ignores SIGINT; the server, sent SIGINT as it starts, still forks it; the
    client keeps Python's own handler and its mask."""
    script = tmp_path / "start.py"
    script.write_text(FORK_SERVER_SCRIPT)
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:4] == [
        "client True",
        "client blocks False",
        "worker True",
        "worker exit 0",
    ], (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr, done.stderr


def test_a_ctrl_c_while_the_fork_server_starts_reaches_the_sweeps_handler(monkeypatch):
    """SIGINT in the middle of the server's start: this process's handler stays in place the
    whole time and runs once the start is over."""
    import multiprocessing.forkserver

    from formcli.sweep import runner

    seen_during_the_start = []

    def starting() -> None:  # (the fork server's start, with a Ctrl-C in the middle)
        seen_during_the_start.append(signal.getsignal(signal.SIGINT))
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(multiprocessing.forkserver, "ensure_running", starting)
    caught = []

    def handler(*_) -> None:
        caught.append(signal.SIGINT)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        runner.start_fork_server()
        deadline = time.monotonic() + 5.0  # another thread may take it; Python runs it here
        while not caught and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert seen_during_the_start == [handler]
    assert caught == [signal.SIGINT]
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])


def test_imported_anywhere_else_it_changes_nothing():
    """Only the fork server's import ignores SIGINT (a test or a documentation tool that
    imports the module must not)."""
    before = signal.getsignal(signal.SIGINT)
    importlib.reload(worker_signals)
    assert signal.getsignal(signal.SIGINT) is before
    assert not worker_signals.imported_by_the_fork_server(sys._getframe())
