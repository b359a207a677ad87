"""Tests of formcli.terminal.signals: one handler for SIGINT and SIGTERM, the previous ones
restored."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Callable

import pytest

from formcli.terminal.signals import StopSignals, interrupted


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


SWALLOWED_START_UP_STOP = """
import signal, sys, weakref
import formcli.__main__ as entry

class Module:
    pass

held = Module()
# the import machinery ignores an exception raised in such a callback (_get_module_lock's
# weakref callback: "Exception ignored in ... SystemExit: 130"), and the start went on
ref = weakref.ref(held, lambda _: entry._stopped(signal.SIGINT, None))
del held
print("the start went on", flush=True)
sys.exit(0)
"""


def _python(source: str, *args: str) -> subprocess.CompletedProcess:
    """``python -c SOURCE ARGS...`` run to its end (at most 60 s), its output captured."""
    return subprocess.run(
        [sys.executable, "-c", source, *args], capture_output=True, text=True, timeout=60
    )


def test_a_start_up_stop_is_never_swallowed(tmp_path):
    """Issue 24: SIGINT while modules load, under load: exit 0 instead of 130, with
    "Exception ignored in ... _get_module_lock ... SystemExit: 130" (the handler's
    SystemExit was raised where CPython ignores exceptions). Now the start-up handler leaves
    at once: exit 130, one line."""
    done = _python(SWALLOWED_START_UP_STOP)
    assert done.returncode == 130, (done.returncode, done.stdout, done.stderr)
    assert "the start went on" not in done.stdout
    assert "stopped by SIGINT while starting" in done.stderr
    assert "Exception ignored" not in done.stderr


SWALLOWED_STOP_IN_A_COMMAND = """
import os, signal, sys, time, weakref
import formcli.__main__ as entry
from formcli.terminal.signals import run_app

class Module:
    pass

def command():  # loaded, before its own handling: a lazy import's lock is collected
    entry.install_start_up_handlers()  # (as main() does first)
    entry._loaded = True

    def collected(_):  # CPython ignores what such a callback raises
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(3):  # the handler runs at one of these lines, inside the callback
            pass

    held = Module()
    ref = weakref.ref(held, collected)
    del held
    for _ in range(2000):  # the rest of the command: 2 s or more
        time.sleep(0.001)
    print("the command ran to its end", flush=True)

run_app(command)
"""


def test_a_stop_swallowed_once_the_modules_are_loaded_is_raised_again():
    """Issue 24: a SIGINT handled inside a callback whose exceptions CPython ignores (the
    import machinery's ``_get_module_lock``, as a command imports lazily) printed
    "Exception ignored ... Traceback ... SystemExit: 130" and the command went on (its exit
    code was 130 only because ``run_app`` remembered the stop). Now the stop is raised again
    once out of the callback: exit 130, one line, no traceback, the command cut short."""
    done = _python(SWALLOWED_STOP_IN_A_COMMAND)
    assert done.returncode == 130, (done.returncode, done.stdout, done.stderr)
    assert "the command ran to its end" not in done.stdout
    assert done.stderr == "formcli: stopped by SIGINT\n", done.stderr


LATE_INTERRUPT = """
import os, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # (a background job ignores it)
from formcli.terminal.signals import run_app

def command():  # its own handling is over: the summary is printed, the process exits
    os.kill(os.getpid(), signal.SIGINT)
    for _ in range(10**7):
        pass
    if sys.argv[1] == "late":
        os.kill(os.getpid(), signal.SIGTERM)  # (a second, while the exit goes on)

run_app(command)
"""


@pytest.mark.parametrize("when", ["in", "late"])
def test_an_interrupt_after_the_command_s_handling_exits_130(when):
    """Issue 24: ``formcli run`` with SIGINT just after the summary: 1 of 24 runs died by
    the signal (status -2, no message). Now an interrupt that escapes a command is one line
    and exit 130, and signals after it do not change that."""
    done = _python(LATE_INTERRUPT, when)
    assert done.returncode == 130, (done.returncode, done.stderr)
    assert "stopped by SIGINT" in done.stderr and "Traceback" not in done.stderr


def _raised(make: Callable[[], None]) -> BaseException:
    try:
        make()
    except BaseException as exc:  # (what the command's handling would see)
        return exc
    raise AssertionError("nothing was raised")


def _wrapped(how: str) -> None:
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as exc:
        if how == "cause":
            raise RuntimeError("Error calling __set_name__ on 'Field' instance") from exc
        if how == "context":
            raise ValueError("raised while the interrupt was handled")  # noqa: B904
        if how == "suppressed":
            raise ValueError("a decision of its own") from None
        raise SystemExit(2)  # noqa: B904


@pytest.mark.parametrize(
    ("how", "expected"),
    [("cause", True), ("context", True), ("suppressed", False), ("exit", False)],
)
def test_interrupted_follows_the_chain_a_traceback_shows(how, expected):
    """Found by CI: SIGINT as ``compare`` imported ``rich.progress`` came back as
    ``RuntimeError: Error calling __set_name__`` (dataclasses wrap what a class's creation
    raised), which the command took for a bug: exit 1 and a traceback. An error raised
    because of an interrupt is one; ``raise ... from None`` and an exit are not."""
    assert interrupted(_raised(lambda: _wrapped(how))) is expected
    assert interrupted(KeyboardInterrupt()) and not interrupted(ValueError("x"))
    assert not interrupted(None)


WRAPPED_INTERRUPT = """
import os, signal
signal.signal(signal.SIGINT, signal.default_int_handler)  # (a background job ignores it)
from formcli.terminal.signals import run_app

def command():
    try:
        os.kill(os.getpid(), signal.SIGINT)  # handled at the next line: inside the try
        for _ in range(10**7):
            pass
    except KeyboardInterrupt as exc:
        raise RuntimeError("Error calling __set_name__") from exc

run_app(command)
"""


def test_an_interrupt_another_error_wrapped_escapes_as_exit_130():
    done = _python(WRAPPED_INTERRUPT)
    assert done.returncode == 130, (done.returncode, done.stderr)
    assert done.stderr == "formcli: stopped by SIGINT\n", done.stderr
