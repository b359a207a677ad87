"""Tests of formcli.terminal.signals: one handler for SIGINT and SIGTERM, the previous ones
restored."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from formcli.terminal.signals import StopSignals


def test_first_signal_asks_to_stop_second_stops_at_once_and_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM)
    with StopSignals() as stop:
        assert stop.signum is None and stop.exit_code == 0 and stop.name == ""
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signum == signal.SIGTERM
        assert (stop.name, stop.exit_code) == ("SIGTERM", 143)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_restore_can_ignore_the_signals_while_the_process_exits():
    before = signal.getsignal(signal.SIGINT)
    stop = StopSignals().__enter__()
    stop._restore(ignore=True)
    try:
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


EXEC_INTERRUPTED = """
import os, signal, sys, threading
# (Python's own handler, even when this process inherited SIGINT ignored: a shell's
# background job, `cmd &` without job control, starts that way)
signal.signal(signal.SIGINT, signal.default_int_handler)
threading.Timer(0.2, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
try:
    exec("while True: pass")  # as dataclasses and numba run generated code
except KeyboardInterrupt:
    pass
from formcli.terminal.signals import run_app
run_app(lambda: sys.exit(int(sys.argv[1])))
"""


@pytest.mark.parametrize("code", [130, 143])
def test_run_app_exits_with_the_code_after_an_interrupt_caught_in_exec(tmp_path, code):
    """A KeyboardInterrupt caught after it passed through ``exec`` makes ``python -m`` die
    by SIGINT at exit (CPython); ``run_app`` still leaves with the command's exit code."""
    (tmp_path / "interrupted_module.py").write_text(EXEC_INTERRUPTED)
    done = subprocess.run(
        [sys.executable, "-m", "interrupted_module", str(code)],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == code, done.stderr
