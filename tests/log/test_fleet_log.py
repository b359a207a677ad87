"""The fleet layout of a log (``log: {layout: fleet}``, ``formcli.log.encoders.fleet``): one
``formcli.FleetStep`` a step that reads back, summarises and lays out as the per-robot layout
of the same run does."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from log_records import assert_steps_are_the_arrays
from paths import load_script

from formcli.errors import ScenarioError
from formcli.log.foxglove_layout import FLEET_PLOT_ROBOTS, layout, source_of
from formcli.log.reader import read_log, summarize_file
from formcli.log.recording import RunRecorder
from formcli.log.run_info import run_info
from formcli.log.writer import RunLogWriter
from formcli.loop.closed_loop import ClosedLoop
from formcli.scenario import scenario_from_data

STEPS = 12


def _grid(layout_name: str | None) -> dict:
    data = load_script("examples/make_grid_formation.py").grid_formation(4, 5, 1.0)
    if layout_name is not None:
        data["log"] = {"layout": layout_name}
    return data


def _record(tmp_path, layout_name: str | None):
    file = scenario_from_data(_grid(layout_name))
    loop = ClosedLoop(file.scenario)
    target = tmp_path / f"{layout_name}.mcap"
    info = run_info(file.scenario, file.text, file.path, loop, STEPS)
    recorder = RunRecorder(loop, RunLogWriter(target, info))
    for _ in range(STEPS):
        recorder.step()
    recorder.close("completed")
    return target


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> tuple:
    """The same 21-robot run logged per robot (the default) and as a fleet."""
    folder = tmp_path_factory.mktemp("fleet")
    return _record(folder, None), _record(folder, "fleet")


def test_a_fleet_log_has_one_message_a_step_and_no_per_robot_topics(logs) -> None:
    _, fleet = logs
    log = read_log(fleet)
    assert log.info.log_layout == "fleet" and log.finished and not log.problems
    assert log.topics["/fleet"] == "formcli.FleetStep"
    assert not [t for t in log.topics if t.startswith("/robots/") or t == "/tf"]
    assert log.steps == STEPS and len(log.robots) == 21


def test_a_fleet_log_reads_back_as_the_per_robot_log_of_the_same_run(logs) -> None:
    per_robot, fleet = (read_log(path) for path in logs)
    assert per_robot.info.log_layout == "per_robot"
    assert list(per_robot.robots) == list(fleet.robots)
    for name, a in per_robot.robots.items():
        b = fleet.robots[name]
        for f in dataclasses.fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            if f.name == "solve_time_ms":  # (wall clock)
                assert va.shape == vb.shape
            elif isinstance(va, np.ndarray) and va.dtype.kind == "f":
                # (the derived fields are computed by numpy over the fleet, not per robot)
                np.testing.assert_allclose(vb, va, rtol=1e-12, atol=1e-12, err_msg=f.name)
            elif isinstance(va, np.ndarray):
                np.testing.assert_array_equal(vb, va, err_msg=f.name)
            else:
                assert vb == va, f.name


def _without_times(value):
    if isinstance(value, dict):
        return {k: _without_times(v) for k, v in value.items() if "time" not in k}
    return value


def test_a_fleet_log_summarises_as_the_per_robot_log(logs) -> None:
    per_robot, fleet = (_without_times(summarize_file(path)) for path in logs)
    assert per_robot == fleet


def test_the_layout_of_a_fleet_log_plots_its_arrays(logs) -> None:
    name, robots, is_fleet = source_of(logs[1])
    assert is_fleet and len(robots) == 21
    config = layout(robots, fleet=True)["configById"]
    paths = [p["value"] for p in config["Plot!fig3_tau_r"]["paths"]]
    assert paths == [f"/fleet.tau_r[{i}]" for i in range(FLEET_PLOT_ROBOTS)]
    assert config["RawMessages!events"]["topicPath"] == "/fleet"
    assert "followTf" not in config["3D!formation"]  # (no /tf frames in a fleet log)
    text = json.dumps(layout(robots))
    assert "/fleet" not in text and "/robots/r01c01/state.tau_r" in text


def test_an_unknown_layout_is_a_located_error() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_data(_grid("columns"))
    assert "log.layout" in str(info.value) and "fleet" in str(info.value)


def test_the_fleet_message_is_what_protobuf_writes_for_its_values() -> None:
    """The encoder packs the arrays' bytes itself: the same bytes as protobuf's own
    serialisation of the decoded values (so any protobuf reader, Foxglove's too, reads it)."""
    from formcli.log import schema
    from formcli.log.encoders.fleet import FleetEncoder

    file = scenario_from_data(_grid(None))
    loop = ClosedLoop(file.scenario)
    encoder = FleetEncoder(run_info(file.scenario, file.text, file.path, loop, 3))
    loop.step()
    data, _ = encoder.encode(loop.step(), 0, 0)
    decoded = schema.FleetStep.FromString(data)
    again = schema.FleetStep(step=decoded.step, time=decoded.time)
    for name, _ in schema.FLEET_STEP_FIELDS[2:]:
        getattr(again, name).extend(getattr(decoded, name))
        assert len(getattr(decoded, name)) == 21, name
    assert again.SerializeToString() == data
    assert decoded.step == 1 and list(decoded.status) == ["solved"] * 21


def test_a_fleet_log_read_a_step_at_a_time_is_its_arrays(logs) -> None:
    """``iter_steps`` cuts each ``/fleet`` message into the robots' records as ``read_log``
    does: the same steps and numbers, in both layouts."""
    per_robot, fleet = logs
    assert assert_steps_are_the_arrays(fleet) == assert_steps_are_the_arrays(per_robot) == STEPS
