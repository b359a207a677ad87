"""Runs stopped from outside: SIGINT and SIGTERM finalise the log; SIGKILL leaves a readable
``.NAME.partial`` file that ``formcli inspect`` reports as unfinished.

Each test starts ``python -m formcli.cli.main run`` on a scenario far too long to finish, waits
until the log has grown past its header (at least one chunk of steps is on disk), and then
sends the signal.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from formcli.log.reader import LogError, read_log

LONG = {
    "name": "long",
    "robots": [
        {"name": "leader", "initial_state": {"speed": 1.0}},
        {"name": "f1", "initial_state": {"x": -0.6, "y": 2.01, "speed": 1.0}},
    ],
    "formation": {
        "followers": [{"name": "f1", "leader": "leader", "distance": 2.1, "angle_deg": 16.7}]
    },
    "leader_reference": {"type": "line", "speed": 1.0},
    "mpc": {"horizon": 10, "control_horizon": 3},
    "simulation": {"dt": 0.05, "duration": 5000.0},  # 100,000 steps: minutes
}
TOTAL = 100_000
TIMEOUT = 120.0


def _start(tmp_path: Path) -> tuple[subprocess.Popen, Path, Path, Path]:
    scenario = tmp_path / "long.yaml"
    scenario.write_text(yaml.safe_dump(LONG))
    out = tmp_path / "long.mcap"
    partial = tmp_path / ".long.mcap.partial"
    stderr = tmp_path / "stderr.txt"
    with stderr.open("wb") as err:
        process = subprocess.Popen(
            [sys.executable, "-m", "formcli.cli.main", "run", str(scenario), "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=err,
            cwd=tmp_path,
        )
    _wait_for_steps(process, partial, stderr)
    return process, out, partial, stderr


def _wait_for_steps(process: subprocess.Popen, partial: Path, stderr: Path) -> None:
    """Until the partial log holds at least one whole step on disk. (Its size growing past
    the first size seen is not enough: on a loaded machine the first look can fall between
    the header's writes, and the rest of the header then reads as steps.)"""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        if process.poll() is not None:
            pytest.fail(f"the run ended early ({process.returncode}): {stderr.read_text()}")
        if partial.exists() and partial.stat().st_size:
            try:
                if read_log(partial).steps > 0:
                    return
            except LogError:  # the header is still being written
                pass
        time.sleep(0.02)
    process.kill()
    pytest.fail("no step was written in time")


def _finish(process: subprocess.Popen) -> int:
    try:
        return process.wait(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        process.kill()
        raise


@pytest.mark.parametrize(
    ("sig", "code", "name"), [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")]
)
def test_signal_stops_at_the_end_of_a_step_and_finalises_the_log(tmp_path, sig, code, name):
    process, out, partial, stderr = _start(tmp_path)
    process.send_signal(sig)
    assert _finish(process) == code
    message = stderr.read_text()
    assert "Traceback" not in message
    assert f"interrupted by {name} after" in message
    assert out.exists() and not partial.exists()
    log = read_log(out)
    assert log.finished and log.result is not None and log.result.status == "interrupted"
    assert 0 < log.steps < TOTAL
    assert log.result.steps == log.steps
    assert f"interrupted by {name}" in log.result.message
    for robot in log.robots.values():  # every step logged whole, in order
        assert list(robot.step) == list(range(log.steps))


def test_killed_run_leaves_a_readable_partial_log(tmp_path):
    process, out, partial, stderr = _start(tmp_path)
    process.send_signal(signal.SIGKILL)
    assert _finish(process) == -signal.SIGKILL
    assert not out.exists()  # never a half-written file under the target name
    assert partial.exists()
    log = read_log(partial)
    assert not log.finished and log.result is None
    assert log.steps > 0
    inspect = subprocess.run(
        [sys.executable, "-m", "formcli.cli.main", "inspect", str(partial), "--json"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert inspect.returncode == 0, inspect.stderr
    summary = json.loads(inspect.stdout)
    assert summary["status"] == "unfinished" and summary["finished"] is False
    assert summary["steps"] == log.steps
    assert set(summary["robots"]) == {"leader", "f1"}
    # a new run refuses to replace the unfinished log without --force
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "formcli.cli.main",
            "run",
            str(tmp_path / "long.yaml"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert again.returncode == 2 and "unfinished log" in again.stderr
    assert "Traceback" not in again.stderr


@pytest.mark.parametrize("gap", [0.0, 0.01, 0.1, 0.5])
def test_a_second_signal_still_finalises_the_log_and_says_so(tmp_path, gap):
    """Issue 11 row 14: a second SIGINT soon after the first (during the last step, the
    finalisation or the summary) stops at once, yet the log is published whole and the
    message says where it is."""
    process, out, partial, stderr = _start(tmp_path)
    process.send_signal(signal.SIGINT)
    time.sleep(gap)
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    assert _finish(process) == 130
    message = stderr.read_text()
    assert "Traceback" not in message
    assert str(out) in message or out.name in message, message
    assert out.exists() and not partial.exists()
    log = read_log(out)
    assert log.finished and log.result is not None and log.result.status == "interrupted"
    assert log.result.steps == log.steps > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.mcap", "long.yaml", "stderr.txt"]


#: Where the start-up signal lands: right after the import of one of these modules ends
#: (``PYTHONPROFILEIMPORTTIME`` prints a line as each import ends). ``formcli.cli`` is the
#: first module the entry point imports after installing its handler; then typer while the
#: command line loads, numpy among ``run``'s own imports (the handler raises inside the
#: import machinery), the closed loop's modules, the scenario's checks (the scenario is read).
START_UP_STAGES = ["formcli.cli", "typer", "formcli.cli.main", "numpy", "formcli.loop.closed_loop"]
START_UP_STAGES += ["formcli.scenario.problem_size"]


def _signal_after_import(process: subprocess.Popen, module: str) -> list[str]:
    """Read ``process``'s stderr until the import of ``module`` ends, then send SIGINT;
    returns the lines read. An event, not a delay: a loaded machine stretches the start."""
    lines = []
    assert process.stderr is not None
    for line in process.stderr:
        lines.append(line)
        if line.startswith("import time:") and line.rsplit("|", 1)[-1].strip() == module:
            process.send_signal(signal.SIGINT)
            return lines
    pytest.fail(f"the run ended ({process.wait()}) before {module} was imported: {lines[-5:]}")


@pytest.mark.parametrize("module", START_UP_STAGES)
def test_ctrl_c_during_start_up_is_clean(tmp_path, module):
    """Issue 11 row 15, issue 24: SIGINT while the modules load, the scenario is read or the
    kernels compile: one line, exit 130 (it was 0 under load, with "Exception ignored in
    ... _get_module_lock ... SystemExit: 130"), no traceback, no partial log left.

    The signal is sent when the import of ``module`` ends, so that it lands at the same
    point of the start however loaded the machine is (a fixed delay landed in Python's own
    start-up under load, before formcli's first line ran, where CPython says "Fatal Python
    error: init_import_site" and exits 1: docs/RELIABILITY.md)."""
    scenario = tmp_path / "long.yaml"
    scenario.write_text(yaml.safe_dump(LONG))
    out = tmp_path / "long.mcap"
    process = subprocess.Popen(
        [sys.executable, "-m", "formcli", "run", str(scenario), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPROFILEIMPORTTIME": "1"},
    )
    try:
        lines = _signal_after_import(process, module)
        _, rest = process.communicate(timeout=TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    message = "".join(
        line for line in lines + rest.splitlines(True) if not line.startswith("import time:")
    )
    assert process.returncode == 130, message
    assert "Traceback" not in message and "KeyboardInterrupt" not in message, message
    assert "Exception ignored" not in message, message
    assert "stopped by SIGINT" in message or "interrupted by SIGINT" in message, message
    assert not (tmp_path / ".long.mcap.partial").exists()
    if out.exists():  # the signal came once steps ran: the log is finalised
        assert read_log(out).finished


SIGNAL_WHILE_THE_LOG_IS_CREATED = """
import os, signal, sys
from formcli import log_writer
create = log_writer.create_partial

def create_then_signal(*args, **kwargs):
    made = create(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGINT)  # handled at the next line of Python: in the writer
    return made

log_writer.create_partial = create_then_signal
from formcli.cli.main import main
sys.argv = ["formcli", "run", "long.yaml", "--out", "long.mcap"]
main()
"""


def test_a_signal_while_the_log_is_created_leaves_no_partial_file(tmp_path):
    """A SIGINT between the partial file's creation and the writer being known to the run's
    handler (a window of a few lines) is handled after it: the empty log is discarded."""
    (tmp_path / "long.yaml").write_text(yaml.safe_dump(LONG))
    done = subprocess.run(
        [sys.executable, "-c", SIGNAL_WHILE_THE_LOG_IS_CREATED],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert done.returncode == 130, done.stderr
    assert "stopped by SIGINT before the first step; no log was written" in done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / ".long.mcap.partial").exists()
    assert not (tmp_path / "long.mcap").exists()


SIGTERM_WHILE_COMPARE_CREATES_A_LOG = """
import os, signal, sys
from formcli.log import writer as log_writer
create = log_writer.create_partial

def create_then_signal(*args, **kwargs):
    made = create(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGTERM)  # compare's stop raises at once: inside the writer
    return made

log_writer.create_partial = create_then_signal
from formcli.cli.main import main
sys.argv = ["formcli", "compare", sys.argv[1], "--solvers", "sdn", "--steps", "3"]
sys.argv += ["--out-dir", "out"]
main()
"""


def test_a_signal_while_compare_creates_a_log_leaves_no_partial_file(tmp_path):
    """Issue 24, found under load: SIGTERM as ``compare`` created a closed loop's log left
    ``.NAME.partial`` behind (compare's stop raises at once, before the writer was on the
    stack that finalises it). Now the signal is held until then: exit 143, the log
    finalised ``interrupted``, no partial file."""
    from paths import PAPER

    done = subprocess.run(
        [sys.executable, "-c", SIGTERM_WHILE_COMPARE_CREATES_A_LOG, str(PAPER)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert done.returncode == 143, done.stderr
    assert "compare stopped by SIGTERM" in done.stderr and "Traceback" not in done.stderr
    out = tmp_path / "out"
    assert not list(out.glob(".*.partial")), sorted(p.name for p in out.iterdir())
    for log in out.glob("*.mcap"):
        assert read_log(log).result.status == "interrupted"


def _long_paper(tmp_path: Path, horizon: int = 150) -> Path:
    """The paper scenario with a long horizon and duration: OSQP's solves take most of each
    step (the issue's h150). 100 s: beyond about 144 s the paper's parabola asks the leader
    for more than its 2 m/s speed limit, which validation refuses."""
    from paths import PAPER

    data = yaml.safe_load(PAPER.read_text())
    data["mpc"]["horizon"] = horizon
    data["simulation"]["duration"] = 100.0
    data["solver"]["on_failure"] = "hold"  # (OSQP is inaccurate on some of these QPs)
    path = tmp_path / "h150.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_ctrl_c_inside_osqp_is_an_interrupt_not_a_solver_failure(tmp_path):
    """Issue 25: SIGINT while OSQP solves (it catches SIGINT itself) gave exit 3 "osqp did
    not solve the QP (status interrupted)" and a log ``aborted``. Now exit 130, the log
    ``interrupted``."""
    scenario = _long_paper(tmp_path)
    out = tmp_path / "o.mcap"
    stderr = tmp_path / "stderr.txt"
    with stderr.open("wb") as err:
        process = subprocess.Popen(
            [sys.executable, "-m", "formcli.cli.main", "run", str(scenario), "--solver", "osqp"]
            + ["--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=err,
            cwd=tmp_path,
        )
    _wait_for_steps(process, tmp_path / ".o.mcap.partial", stderr)
    process.send_signal(signal.SIGINT)
    assert _finish(process) == 130, stderr.read_text()
    assert "Traceback" not in stderr.read_text()
    log = read_log(out)
    assert log.finished and log.result.status == "interrupted", log.result


def test_compare_stopped_by_a_signal_exits_with_its_code(tmp_path):
    """Issue 24/25: ``compare --out-dir DIR`` with SIGINT at 3 s exited 0 ("Solver
    interrupted"); ``compare --json`` swallowed the signal, ran on, exited 0. Now exit 130
    (143 for SIGTERM), no JSON on stdout, no traceback, each log written finalised.

    Each signal is sent on an event, not after a delay: SIGINT once DIR exists (compare
    makes it under its own stop handling, as view 1, the same QPs solved by both solvers,
    starts: the issue's 3 s), SIGTERM once the first closed loop's log is being written."""
    scenario = _long_paper(tmp_path, horizon=60)
    stages = ((signal.SIGINT, 130, lambda out: out.is_dir()),)
    stages += ((signal.SIGTERM, 143, lambda out: any(out.glob(".*.mcap.partial"))),)
    for sig, code, started in stages:
        out_dir = tmp_path / f"out-{code}"
        process = subprocess.Popen(
            [sys.executable, "-m", "formcli.cli.main", "compare", str(scenario), "--json"]
            + ["--solvers", "sdn,osqp", "--out-dir", str(out_dir), "--steps", "100"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
        )
        try:
            deadline = time.monotonic() + TIMEOUT
            while not started(out_dir):
                assert process.poll() is None, process.communicate()
                assert time.monotonic() < deadline, "compare did not reach its stage in time"
                time.sleep(0.01)
            process.send_signal(sig)
            stdout, message = process.communicate(timeout=TIMEOUT)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        assert process.returncode == code, message
        assert "{" not in stdout, stdout  # no (partial) JSON
        assert "Traceback" not in message and "compare stopped by" in message, message
        for log in out_dir.glob("*.mcap"):
            assert read_log(log).result.status == "interrupted"
        assert not list(out_dir.glob(".*.partial"))


WRAPPED_INTERRUPT_IN = """
import os, signal, sys
import formcli.cli.{module} as command
shown = command.progress_bar

def progress_bar():  # a signal while rich.progress loads: dataclasses wrap the interrupt
    try:
        for _ in range({signals}):
            os.kill(os.getpid(), signal.SIGINT)  # handled at the next line: inside the try
    except KeyboardInterrupt as exc:
        raise RuntimeError("Error calling __set_name__ on 'Field' instance 'fields'") from exc
    return shown()

command.progress_bar = progress_bar
from formcli.cli.main import main
sys.argv = ["formcli", *sys.argv[1:]]
main()
"""


@pytest.mark.parametrize(
    ("module", "signals", "args", "said", "logs"),
    [
        ("compare", 1, ["compare", "paper.yaml", "--solvers", "sdn", "--out-dir", "out"],
         "compare stopped by SIGINT; no results; the logs written so far in out", 0),
        ("main", 2, ["run", "paper.yaml", "--out", "out/paper.mcap"],
         "stopped by SIGINT; the log", 1),
    ],
)  # fmt: skip
def test_an_interrupt_that_another_error_wrapped_is_still_a_stop(
    tmp_path, module, signals, args, said, logs
):
    """Found by CI: SIGINT as ``compare --out-dir`` imported ``rich.progress`` came back as
        ``RuntimeError: Error calling __set_name__`` and compare took it for a bug (exit 1, a
        traceback). An error raised because of the stop's interrupt is the stop: exit 130, its
        one message, the logs finalised ``interrupted`` (compare makes its bar before them,
    so none). (``run``: the first signal asks to stop,
        the second stops at once, both as the progress bar is made after the first step.)"""
    from paths import PAPER

    (tmp_path / "paper.yaml").write_text(PAPER.read_text())
    (tmp_path / "out").mkdir()
    done = subprocess.run(
        [sys.executable, "-c", WRAPPED_INTERRUPT_IN.format(module=module, signals=signals)] + args,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert done.returncode == 130, done.stderr
    assert said in done.stderr and "Traceback" not in done.stderr, done.stderr
    if logs:
        assert "paper.mcap holds 1 step (finalised)" in done.stderr, done.stderr
    kept = list((tmp_path / "out").iterdir())
    assert len(kept) == logs and all(read_log(p).result.status == "interrupted" for p in kept)
