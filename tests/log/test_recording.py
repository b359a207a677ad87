"""Tests of formcli.log.recording: every step written and judged, the log finalised with the
loop's counts and the formation verdict."""

from __future__ import annotations

from paths import PAPER

from formcli.log.reader import read_log, summarize
from formcli.log.recording import RunRecorder
from formcli.log.run_info import run_info
from formcli.log.writer import RunLogWriter
from formcli.loop.closed_loop import ClosedLoop
from formcli.scenario import read_scenario


def test_the_recorder_writes_judges_and_finalises(tmp_path) -> None:
    file = read_scenario(PAPER)
    loop = ClosedLoop(file.scenario)
    target = tmp_path / "run.mcap"
    writer = RunLogWriter(target, run_info(file.scenario, file.text, PAPER, loop, 6))
    recorder = RunRecorder(loop, writer)
    records = [recorder.step() for _ in range(6)]
    assert recorder.steps_written == 6 and [r.index for r in records] == list(range(6))
    closed = recorder.close("completed")
    log = read_log(target)
    assert log.finished and log.result.status == "completed" and log.steps == 6
    assert closed.extra == log.result.extra
    assert log.result.extra["on_failure"] == "abort"
    # the verdict judged as the steps came equals the one judged from the log afterwards
    assert log.result.extra["formation"] == summarize(log)["formation"]
    assert set(log.result.extra["formation"]["robots"]) == {"follower1", "follower2"}
