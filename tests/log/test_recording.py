"""Tests of formcli.log.recording: every step written and judged, the log finalised with the
loop's counts and the formation verdict."""

from __future__ import annotations

import numpy as np
from paths import PAPER, SCENARIOS, load_script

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
    # one phase, whose verdict is the run's: judged once, no phases written
    assert recorder.phases is None and "phases" not in log.result.extra["formation"]


def test_a_run_whose_formation_changes_is_judged_by_phase_too(tmp_path) -> None:
    path = SCENARIOS / "line-to-wedge.yaml"
    file = read_scenario(path)
    loop = ClosedLoop(file.scenario)
    assert loop.schedule.changes_formation
    target = tmp_path / "run.mcap"
    writer = RunLogWriter(target, run_info(file.scenario, file.text, path, loop, 4))
    recorder = RunRecorder(loop, writer)
    for _ in range(4):
        recorder.step()
    extra = recorder.close("completed").extra
    assert recorder.phases is not None and [p["phase"] for p in extra["formation"]["phases"]] == [0]
    assert extra["formation_changes"] == read_log(target).result.extra["formation_changes"]


def _set_up_lookups(tmp_path, monkeypatch, rows: int, columns: int) -> dict[str, int]:
    """Calls of the scenario's look-ups while a grid's warnings, loop, log header, writer
    and recorder are made; the scenario text must not be parsed again."""
    import yaml

    from formcli.log.encoders import metadata
    from formcli.scenario import Scenario, scenario_from_data

    grid = load_script("examples/make_grid_formation.py").grid_formation(rows, columns)
    scenario = scenario_from_data(grid).scenario
    calls = {"follower": 0, "robot": 0, "control_order": 0}
    with monkeypatch.context() as patch:
        for name in calls:
            original = getattr(Scenario, name)

            def counted(self, *args, _name=name, _original=original):
                calls[_name] += 1
                return _original(self, *args)

            patch.setattr(Scenario, name, counted)

        def no_second_parse(*args, **kwargs):
            raise AssertionError("the scenario text was parsed again")

        patch.setattr(metadata.yaml, "load", no_second_parse)
        scenario.warnings()
        loop = ClosedLoop(scenario)
        folder = tmp_path / f"grid{rows}x{columns}"
        folder.mkdir()
        info = run_info(scenario, yaml.safe_dump(grid), folder / "grid.yaml", loop, 3)
        RunRecorder(loop, RunLogWriter(folder / "grid.mcap", info)).close("completed")
    return calls


def test_set_up_scans_no_robot_list_per_robot(tmp_path, monkeypatch):
    """Issue 22: set-up is linear in the robots. Reading the scenario's warnings, building
    the loop, the log's header, its writer and the recorder look robots up by scanning the
    lists (``Scenario.follower``, ``robot``) as often for 61 robots as for 11 (once per root
    here and there, never per robot), order the robots once, and never parse the scenario
    text again (the log's encoders take the run's model)."""
    small = _set_up_lookups(tmp_path, monkeypatch, 2, 5)
    large = _set_up_lookups(tmp_path, monkeypatch, 6, 10)
    assert small == large, (small, large)
    assert large["follower"] == 0 and large["control_order"] == 1, large


def test_the_safety_verdict_reads_the_fleets_states_in_the_run_order(tmp_path) -> None:
    # a follower listed before its leader: the control order differs from the run's, and
    # the tracker gets the loop's arrays reordered, the states of the records, no record made
    from formcli.records import RobotSteps

    text = PAPER.read_text()
    file = read_scenario(PAPER)
    data = file.scenario.model_dump()
    data["robots"] = data["robots"][::-1]  # followers first
    from formcli.scenario import Scenario

    scenario = Scenario.model_validate(data)
    loop = ClosedLoop(scenario)
    assert [a.name for a in loop.agents] != [r.name for r in scenario.robots]
    writer = RunLogWriter(tmp_path / "run.mcap", run_info(scenario, text, PAPER, loop, 4))
    recorder = RunRecorder(loop, writer)
    seen = []
    add = recorder.safety.add_step
    recorder.safety.add_step = lambda t, states: (seen.append(states.copy()), add(t, states))
    for _ in range(4):
        record = recorder.step()
        assert isinstance(record.robots, RobotSteps) and record.robots._items == [None] * 3
        by_name = {r.name: r.state for r in record.robots}
        expected = np.array([by_name[n] for n in recorder.safety.names])
        np.testing.assert_array_equal(seen[-1], expected)
    assert recorder.safety.names == [r.name for r in scenario.robots]
    recorder.close("completed")
