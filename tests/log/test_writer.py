"""Tests of formcli.log.writer: topics, schemas, times, the 3D scene, events, metadata, files.

Every message is decoded with the ``mcap`` reader and the protobuf schemas stored in the file
(``log_records.decode_all``), never with the writer's classes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
from pathlib import Path

import numpy as np
import pytest
from log_records import DT, decode_all, make_info, make_step
from mcap.reader import make_reader
from paths import PAPER

import formcli.log.encoders.scene
from formcli.log import schema as log_schema
from formcli.log.writer import (
    LINK_ERROR_SCALE,
    RunLogWriter,
    StepEncoder,
    link_color,
    partial_path,
)
from formcli.records import RunInfo, RunSummary, StepRecord

PER_STEP = {"state", "solver"}
NAMES = ("leader", "follower1", "follower2")


def write_log(path: Path, n: int = 12, status: str = "completed", **kw: object) -> RunInfo:
    info = kw.pop("info", None) or make_info(n)
    w = RunLogWriter(path, info, **kw)
    for k in range(n):
        w.write_step(make_step(k, info))
    w.close(RunSummary(status=status, steps=n, message="done"))
    return info


def by_topic(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for d in decode_all(path):
        out.setdefault(d.topic, []).append(d)
    return out


def scene_entities(msg) -> dict:
    return {e.id: e for e in msg.entities}


def test_topics_and_schemas(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = write_log(path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    expected = {
        "/tf": "foxglove.FrameTransforms",
        "/scene": "foxglove.SceneUpdate",
        "/scene/trails": "foxglove.SceneUpdate",
        "/scene/static": "foxglove.SceneUpdate",
        "/events": "foxglove.Log",
    }
    for r in info.robots:
        expected[f"/robots/{r.name}/state"] = "formcli.RobotStep"
        expected[f"/robots/{r.name}/solver"] = "formcli.SolverStep"
    assert topics == expected
    assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
    assert {s.encoding for s in summary.schemas.values()} == {"protobuf"}
    counts = {
        summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()
    }
    for r in info.robots:
        assert counts[f"/robots/{r.name}/state"] == counts[f"/robots/{r.name}/solver"] == 12
    assert counts["/tf"] == counts["/scene"] == 12
    assert counts["/scene/static"] == 1
    assert counts["/scene/trails"] == 3  # steps 0, 5, 10 (0.25 s at dt = 0.05 s)
    assert counts["/events"] == 9  # steps 0, 5, 10 did not converge, for 3 robots


def test_every_message_decodes_from_the_schemas_in_the_file(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path)
    messages = decode_all(path)
    assert len(messages) == 12 * 8 + 1 + 3 + 9
    state = next(d.message for d in messages if d.schema == "formcli.RobotStep")
    # decoded by classes built from the file, not by the writer's
    assert type(state) is not log_schema.RobotStep
    assert state.DESCRIPTOR.file.pool is not log_schema.RobotStep.DESCRIPTOR.file.pool
    fields = [f.name for f in state.DESCRIPTOR.fields]
    assert fields == [name for name, _ in log_schema.ROBOT_STEP_FIELDS]
    assert "tracking_error" in fields
    solver = next(d.message for d in messages if d.schema == "formcli.SolverStep")
    assert [f.name for f in solver.DESCRIPTOR.fields] == [
        name for name, _ in log_schema.SOLVER_STEP_FIELDS
    ]
    assert [f.name for f in solver.DESCRIPTOR.fields][-1] == "obstacles_slack_m"


def test_log_times_are_simulation_ns(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path)
    topics = by_topic(path)
    for topic in ("/robots/follower1/state", "/tf", "/scene"):
        assert [d.log_time for d in topics[topic]] == [round(k * DT * 1e9) for k in range(12)]
        assert [d.sequence for d in topics[topic]] == list(range(12))
        assert all(d.publish_time == d.log_time for d in topics[topic])
    assert [d.log_time for d in topics["/scene/static"]] == [0]
    assert [d.log_time for d in topics["/scene/trails"]] == [
        round(k * DT * 1e9) for k in (0, 5, 10)
    ]
    assert [d.sequence for d in topics["/events"]] == list(range(1, 10))


def test_state_and_solver_fields(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = make_info()
    steps = [make_step(k, info) for k in range(3)]
    robot = steps[2].robots[1]
    steps[2] = dataclasses.replace(
        steps[2],
        robots=(
            steps[2].robots[0],
            dataclasses.replace(robot, solve=dataclasses.replace(robot.solve, policy="hold")),
            steps[2].robots[2],
        ),
    )
    with RunLogWriter(path, info) as w:
        for s in steps:
            w.write_step(s)
    topics = by_topic(path)
    st = topics["/robots/follower1/state"][2].message
    x, y, psi, u, omega = robot.state
    assert (st.step, st.time, st.x, st.y, st.psi, st.u, st.omega) == (
        2,
        2 * DT,
        x,
        y,
        psi,
        u,
        omega,
    )
    assert (st.tau_r, st.tau_l) == tuple(robot.torque)
    assert (st.ref_x, st.ref_y, st.ref_psi) == tuple(robot.reference)
    assert st.distance_error == pytest.approx(robot.distance - robot.desired_distance)
    assert st.angle_error_deg == pytest.approx(math.degrees(robot.angle_error))
    assert abs(st.angle_error_deg) < 10  # 3.1 - (-3.098) wraps to about -4.8 deg
    ref = robot.reference
    assert st.tracking_error == pytest.approx(math.hypot(x - ref[0], y - ref[1]))
    leader = topics["/robots/leader/state"][0].message
    assert math.isnan(leader.distance) and math.isnan(leader.angle_error_deg)
    so = topics["/robots/follower1/solver"][2].message
    assert (so.step, so.status, so.converged, so.iterations) == (2, "solved", True, 8)
    assert so.residual == robot.solve.residual
    assert so.solve_time_ms == pytest.approx(robot.solve.solve_time * 1e3)
    assert so.policy == "hold"
    assert topics["/robots/follower1/solver"][1].message.policy == ""


def test_tf(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path)
    step = make_step(3, make_info())
    tf = by_topic(path)["/tf"][3].message
    assert [t.child_frame_id for t in tf.transforms] == list(NAMES)
    t1 = tf.transforms[1]
    x, y, psi = step.robots[1].state[:3]
    assert t1.parent_frame_id == "world"
    assert (t1.translation.x, t1.translation.y, t1.translation.z) == (x, y, 0.0)
    assert t1.rotation.z == pytest.approx(math.sin(psi / 2))
    assert t1.rotation.w == pytest.approx(math.cos(psi / 2))
    assert t1.timestamp.seconds * 10**9 + t1.timestamp.nanos == round(3 * DT * 1e9)


def test_static_scene_bodies_and_reference_path(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = make_info(40, scenario_text=PAPER.read_text())
    write_log(path, 40, info=info)
    (static,) = by_topic(path)["/scene/static"]
    entities = scene_entities(static.message)
    assert set(entities) == {f"robot/{n}" for n in NAMES} | {"path/leader"}
    for name in NAMES:
        body = entities[f"robot/{name}"]
        assert body.frame_id == name and body.frame_locked
        assert body.lifetime.seconds == body.lifetime.nanos == 0
        assert len(body.cubes) == 1 and len(body.arrows) == 1 and body.texts[0].text == name
        assert body.cubes[0].size.x == pytest.approx(0.2)
        assert (body.arrows[0].pose.orientation.w, body.arrows[0].pose.orientation.z) == (1, 0)
    path_line = entities["path/leader"].lines[0]
    assert entities["path/leader"].frame_id == "world"
    assert len(path_line.points) == 41  # planned steps + 1, at 0 .. 40 dt
    last = path_line.points[-1]
    assert (last.x, last.y) == pytest.approx((2.0, 0.0))  # 1 m/s along x, straight until x = 5


def test_static_scene_without_a_valid_scenario_has_bodies_only(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path)
    (static,) = by_topic(path)["/scene/static"]
    assert set(scene_entities(static.message)) == {f"robot/{n}" for n in NAMES}


def test_scene_entities_are_stable_and_placed(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = write_log(path)
    scenes = [d.message for d in by_topic(path)["/scene"]]
    expected = {f"trail-head/{n}" for n in NAMES} | {"reference/leader"}
    expected |= {f"desired/{n}" for n in NAMES[1:]} | {f"link/{n}" for n in NAMES[1:]}
    for k, scene in enumerate(scenes):
        entities = scene_entities(scene)
        assert set(entities) == expected, k
        assert len(scene.entities) == len(expected)  # no duplicates: a viewer updates them
        assert not scene.deletions
        for e in scene.entities:
            assert e.frame_id == "world" and not e.frame_locked
            assert e.lifetime.seconds == e.lifetime.nanos == 0
            assert e.timestamp.seconds * 10**9 + e.timestamp.nanos == round(k * DT * 1e9)
    step = make_step(7, info)
    entities = scene_entities(scenes[7])
    f1, f2 = step.robots[1], step.robots[2]
    ghost = entities["desired/follower1"]
    pose = ghost.cubes[0].pose
    assert (pose.position.x, pose.position.y) == tuple(f1.reference[:2])
    assert pose.orientation.z == pytest.approx(math.sin(f1.reference[2] / 2))
    assert ghost.arrows[0].pose.position.x == f1.reference[0]
    assert ghost.cubes[0].color.a < 1
    line = entities["link/follower2"].lines[0]
    assert [(p.x, p.y) for p in line.points] == [tuple(f2.state[:2]), tuple(f1.state[:2])]
    error = math.hypot(*(f2.state[:2] - f2.reference[:2]))
    c = line.color
    assert (c.r, c.g, c.b, c.a) == pytest.approx(link_color(error))
    ref = entities["reference/leader"].spheres[0].pose.position
    assert (ref.x, ref.y) == tuple(step.robots[0].reference[:2])
    head = entities["trail-head/leader"].lines[0].points
    start = make_step(5, info).robots[0].state[:2]  # last stored trail point
    assert [(p.x, p.y) for p in head] == [tuple(start), tuple(step.robots[0].state[:2])]


def test_trails_are_decimated_and_bounded(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(formcli.log.encoders.scene, "TRAIL_POINTS", 4)
    path = tmp_path / "run.mcap"
    info = write_log(path, 40)
    trails = by_topic(path)["/scene/trails"]
    assert [round(d.log_time / (DT * 1e9)) for d in trails] == list(range(0, 40, 5))
    lengths = [len(scene_entities(d.message)["trail/leader"].lines[0].points) for d in trails]
    assert lengths == [1, 2, 3, 4, 4, 4, 4, 4]
    last = scene_entities(trails[-1].message)["trail/follower1"].lines[0].points
    expected = [tuple(make_step(k, info).robots[1].state[:2]) for k in (20, 25, 30, 35)]
    assert [(p.x, p.y) for p in last] == expected


def test_link_colour_scale() -> None:
    assert link_color(0.0) == pytest.approx((0.1, 0.8, 0.1, 1.0))  # green
    assert link_color(LINK_ERROR_SCALE / 2) == pytest.approx((1.0, 0.8, 0.1, 1.0))  # yellow
    assert link_color(LINK_ERROR_SCALE) == pytest.approx((1.0, 0.0, 0.1, 1.0))  # red
    assert link_color(10.0) == link_color(LINK_ERROR_SCALE)
    assert link_color(float("nan"))[:3] == (0.5, 0.5, 0.5)
    reds = [link_color(e)[0] for e in np.linspace(0, LINK_ERROR_SCALE, 11)]
    assert reds == sorted(reds)


def _with_solve(step: StepRecord, i: int, **changes: object) -> StepRecord:
    robots = list(step.robots)
    robots[i] = dataclasses.replace(robots[i], **changes)
    return dataclasses.replace(step, robots=tuple(robots))


def test_events(tmp_path: Path) -> None:
    """Not converged, failure policies and torque limits reached and left go to /events."""
    info = make_info(6, scenario_text=PAPER.read_text())  # torque limits +-0.5 N m
    steps = []
    for k in range(6):
        step = make_step(k, info)
        for i, r in enumerate(step.robots):  # converged, away from the limits by default
            step = _with_solve(
                step,
                i,
                torque=np.array([0.1, -0.1]),
                solve=dataclasses.replace(r.solve, converged=True, status="solved"),
            )
        steps.append(step)
    f1 = steps[1].robots[1]
    steps[1] = _with_solve(
        steps[1], 1, solve=dataclasses.replace(f1.solve, converged=False, status="max_iter")
    )
    steps[2] = _with_solve(
        steps[2], 2, solve=dataclasses.replace(steps[2].robots[2].solve, policy="fallback:osqp")
    )
    steps[3] = _with_solve(
        steps[3], 0, solve=dataclasses.replace(steps[3].robots[0].solve, policy="abort")
    )
    for k in (3, 4):  # the leader's right wheel at its upper limit (within 1e-6 N m)
        steps[k] = _with_solve(steps[k], 0, torque=np.array([0.5 - 1e-9, 0.0]))
    steps[4] = _with_solve(steps[4], 1, torque=np.array([0.1, -0.5]))
    path = tmp_path / "run.mcap"
    with RunLogWriter(path, info) as w:
        for s in steps:
            w.write_step(s)
    events = by_topic(path)["/events"]
    got = [(round(d.log_time / (DT * 1e9)), d.message.level, d.message.name) for d in events]
    log = type(events[0].message)
    assert got == [
        (1, log.WARNING, "follower1"),  # not converged
        (2, log.WARNING, "follower2"),  # fallback
        (3, log.ERROR, "leader"),  # abort
        (3, log.INFO, "leader"),  # right torque at its max limit
        (4, log.INFO, "follower1"),  # left torque at its min limit
        (5, log.INFO, "leader"),  # right torque off its limit
        (5, log.INFO, "follower1"),  # left torque off its limit
    ]
    texts = [d.message.message for d in events]
    assert "not converged" in texts[0] and "max_iter" in texts[0] and "step 1" in texts[0]
    assert "fallback solver osqp" in texts[1]
    assert "'abort'" in texts[2]
    assert "right torque at its max limit 0.5 N·m" in texts[3]
    assert "left torque at its min limit -0.5 N·m" in texts[4]
    assert "off its max limit" in texts[5]
    assert all(
        d.message.timestamp.seconds * 10**9 + d.message.timestamp.nanos == d.log_time
        for d in events
    )


def test_metadata_and_attachment(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = write_log(path)
    with path.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = list(reader.iter_attachments())
    run = meta["formcli.run"]
    assert run["scenario_name"] == "chain"
    assert run["scenario_path"] == "scenarios/chain.yaml"
    assert run["solver"] == "sdnn"
    assert run["dt"] == "0.05" and run["planned_steps"] == "12"
    assert '"leader": null' in run["robots"]
    assert run["torque_limits"] == "null"  # the synthetic scenario text is not a scenario
    assert json.loads(run["scene"])["link_error_scale_m"] == LINK_ERROR_SCALE
    assert meta["formcli.versions"] == info.versions
    assert meta["formcli.result"] == {"status": "completed", "steps": "12", "message": "done"}
    assert [(a.name, a.media_type, a.data) for a in attachments] == [
        ("scenario.yaml", "application/yaml", info.scenario_text.encode())
    ]


def test_torque_limits_metadata(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path, 2, info=make_info(2, scenario_text=PAPER.read_text()))
    with path.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert json.loads(meta["formcli.run"]["torque_limits"]) == {
        "min": [-0.5, -0.5],
        "max": [0.5, 0.5],
    }


def test_partial_file_renamed_on_close(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = make_info()
    w = RunLogWriter(path, info)
    w.write_step(make_step(0, info))
    assert partial_path(path) == tmp_path / ".run.mcap.partial"
    assert partial_path(path).exists() and not path.exists()
    w.close(RunSummary("completed", 1))
    assert path.exists() and not partial_path(path).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_existing_target_needs_force(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"old")
    with pytest.raises(FileExistsError):
        RunLogWriter(path, make_info())
    assert path.read_bytes() == b"old"
    assert not partial_path(path).exists()
    write_log(path, force=True)
    assert path.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_unknown_robot_is_rejected(tmp_path: Path) -> None:
    info = make_info()
    step = make_step(0, info)
    step = _with_solve(step, 0, name="stranger")
    with RunLogWriter(tmp_path / "run.mcap", info) as w:
        with pytest.raises(KeyError, match="stranger"):
            w.write_step(step)


def test_context_manager_aborts_on_exception(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = make_info()
    with pytest.raises(RuntimeError, match="boom"):
        with RunLogWriter(path, info) as w:
            w.write_step(make_step(0, info))
            w.write_step(make_step(1, info))
            raise RuntimeError("boom")
    assert path.exists() and not partial_path(path).exists()
    with path.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["formcli.result"]["status"] == "aborted"
    assert meta["formcli.result"]["steps"] == "2"
    assert "boom" in meta["formcli.result"]["message"]


def test_explicit_close_inside_with(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = make_info()
    with RunLogWriter(path, info) as w:
        w.write_step(make_step(0, info))
        w.close(RunSummary("interrupted", 1, "ctrl-c"))
    assert w.closed and path.exists()
    with pytest.raises(RuntimeError):
        w.write_step(make_step(1, info))


def _bytes(path: Path, n: int, **kw: object) -> bytes:
    info = make_info(n, scenario_text=PAPER.read_text())
    with RunLogWriter(path, info, **kw) as w:
        for k in range(n):
            w.write_step(make_step(k, info, solve_time=0.002))
        w.close(RunSummary("completed", n))
    return path.read_bytes()


def test_deterministic_bytes(tmp_path: Path) -> None:
    assert _bytes(tmp_path / "a.mcap", 12) == _bytes(tmp_path / "b.mcap", 12)


def test_fast_message_writer_writes_the_same_bytes_as_mcaps(tmp_path: Path) -> None:
    # several chunks, so chunk indexes and message indexes are compared too
    fast = _bytes(tmp_path / "fast.mcap", 300)
    plain = _bytes(tmp_path / "plain.mcap", 300, fast=False)
    assert fast == plain
    with (tmp_path / "fast.mcap").open("rb") as f:
        assert make_reader(f).get_summary().statistics.chunk_count > 2


def test_encoder_and_writer_write_a_run_of_converged_steps(tmp_path: Path) -> None:
    """400 converged steps of the paper's three robots are encoded and written, no events.

    Their cost (about 0.1 ms a step) is measured by the benchmark, not here.
    """
    n = 400
    info = make_info(n, scenario_text=PAPER.read_text())
    steps = [make_step(k, info, solve_time=0.002) for k in range(n)]
    for k, s in enumerate(steps):  # no events: converged steps, as in the paper run
        for i, r in enumerate(s.robots):
            s = _with_solve(s, i, solve=dataclasses.replace(r.solve, converged=True))
        steps[k] = s
    encoder = StepEncoder(info)
    topics = {topic for s in steps for topic, _ in encoder.encode(s)}
    assert "/events" not in topics and "/tf" in topics
    with RunLogWriter(tmp_path / "run.mcap", info) as w:
        for s in steps:
            w.write_step(s)
        assert w.steps_written == n


def _panels(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict) and node["direction"] in ("row", "column")
    return _panels(node["first"]) + _panels(node["second"])


def test_example_layout_addresses_the_logs_topics_and_fields() -> None:
    """examples/foxglove-layout.json (Foxglove's layout export format) fits a paper log."""
    from formcli.golden import CASES

    layout = json.loads((PAPER.parents[1] / "examples" / "foxglove-layout.json").read_text())
    assert set(layout) >= {"configById", "globalVariables", "userNodes", "layout"}
    panels = _panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = [p.split("!")[0] for p in panels]
    assert kinds.count("3D") == 1 and kinds.count("RosOut") == 1 and kinds.count("Plot") >= 7
    fields: dict[str, set[str]] = {}
    for d in decode_all(CASES[0].golden_path()):
        fields.setdefault(d.topic, {f.name for f in d.message.DESCRIPTOR.fields})
    config = layout["configById"]
    three_d = config["3D!formation"]
    assert three_d["followTf"] == "leader"
    assert set(three_d["topics"]) == {"/scene", "/scene/trails", "/scene/static"}
    assert set(three_d["topics"]) <= set(fields)
    with CASES[0].golden_path().open("rb") as f:
        channels = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert config["RosOut!events"]["topicToRender"] == "/events" in channels
    plotted = set()
    for panel, cfg in config.items():
        if not panel.startswith("Plot!"):
            continue
        for series in cfg["paths"]:
            topic, field = series["value"].rsplit(".", 1)
            assert field in fields[topic], series["value"]
            plotted.add((topic.rsplit("/", 1)[-1], field))
    for name in NAMES:  # the paper's Figs. 3-6 for every robot, and the solver statistics
        assert {f"/robots/{name}/state.{f}" for f in ("tau_r", "tau_l", "omega", "u")} <= {
            s["value"] for cfg in config.values() for s in cfg.get("paths", [])
        }
    assert {
        ("solver", "iterations"),
        ("solver", "residual"),
        ("solver", "solve_time_ms"),
    } <= plotted


SAFETY_SCENE = {
    "name": "safety-scene",
    "robots": [
        {"name": "leader", "initial_state": {"speed": 1.0}, "radius": 0.25},
        {"name": "follower1", "initial_state": {"x": -1.0, "speed": 1.0}},
        {
            "name": "follower2",
            "initial_state": {"x": -2.0, "speed": 1.5},
            "speed_limits": [-0.2, 1.2],
        },
    ],
    "formation": {
        "convention": "heading",
        "followers": [
            {"name": "follower1", "leader": "leader", "distance": 1.0, "angle_deg": 180.0},
            {"name": "follower2", "leader": "follower1", "distance": 1.0, "angle_deg": 180.0},
        ],
    },
    "leader_reference": {"type": "line", "speed": 1.0},
    "safety": {"avoid_obstacles": False},
    "obstacles": [
        {"type": "circle", "center": [3.0, 0.0], "radius": 0.3},
        {"type": "polygon", "points": [[5, -3], [7, -3], [7, -2]]},
        {"type": "wall", "points": [[0, 2], [6, 2]], "thickness": 0.2},
        {"type": "moving_circle", "center": [2.0, -5.0], "radius": 0.3, "velocity": [0.0, 0.5]},
    ],
    "simulation": {"dt": 0.05, "duration": 6.0},
}
"""A column driven through a circle on its path (obstacle avoidance off), follower2 starting
above its speed limit, one obstacle of every kind."""


def test_bodies_obstacles_and_safety_events_in_the_log(write_scenario, tmp_path: Path) -> None:
    from cli_helpers import invoke

    out = tmp_path / "safety.mcap"
    result = invoke("run", write_scenario(SAFETY_SCENE), "--out", out)
    assert result.exit_code == 0, result.output
    topics = by_topic(out)
    (static,) = topics["/scene/static"]
    entities = scene_entities(static.message)
    for name, radius in (("leader", 0.25), ("follower1", 0.1)):
        (disc,) = entities[f"robot/{name}"].cylinders
        assert (disc.size.x, disc.size.y) == pytest.approx((2 * radius, 2 * radius))
        assert disc.color.a < 1  # translucent: the cube shows through it
    circle = entities["obstacle/0"].cylinders[0]
    assert (circle.pose.position.x, circle.pose.position.y, circle.size.x) == (3.0, 0.0, 0.6)
    assert len(entities["obstacle/1"].triangles[0].points) == 3  # one triangle
    wall = entities["obstacle/2"]
    assert wall.cubes[0].size.x == pytest.approx(6.0) and len(wall.cylinders) == 2
    assert "obstacle/3" not in entities  # it moves: on /scene
    for k in (0, 40):  # at center + velocity * t
        moving = scene_entities(topics["/scene"][k].message)["obstacle/3"].cylinders[0]
        assert moving.pose.position.x == 2.0
        assert moving.pose.position.y == pytest.approx(-5.0 + 0.5 * k * DT)
    events = [(e.message.level, e.message.name, e.message.message) for e in topics["/events"]]
    collisions = [e for e in events if e[2].startswith("COLLISION")]
    assert [name for _, name, _ in collisions] == ["leader", "follower1", "follower2"]
    assert all(level == 4 and "obstacles[0] (circle)" in text for level, _, text in collisions)
    apart = [e for e in events if "apart again" in e[2]]
    assert len(apart) == 3 and all(level == 2 for level, _, _ in apart)
    (over,) = [e for e in events if "beyond its limit" in e[2]]
    assert over[:2] == (3, "follower2") and "speed 1.500 m/s" in over[2] and "step 0" in over[2]
    from formcli.log.reader import read_log

    safety = read_log(out).result.extra["safety"]  # the verdict in the result metadata
    assert not safety["safe"] and safety["obstacle_contacts"] >= 3


def test_links_and_slot_labels_follow_the_formation_taken(tmp_path: Path) -> None:
    """A step that takes a formation (``StepRecord.slots``, issue 21) moves the links to the
    robots now followed and labels the ghosts with the slot taken; before it the scene has
    the scenario's links and no label."""
    path = tmp_path / "run.mcap"
    info = make_info(12)
    swap = (("follower1", "follower2", "follower2"), ("follower2", "follower1", "leader"))
    with RunLogWriter(path, info) as w:
        for k in range(12):
            step = make_step(k, info)
            w.write_step(dataclasses.replace(step, slots=swap) if k == 5 else step)
        w.close(RunSummary(status="completed", steps=12))
    scenes = [scene_entities(d.message) for d in by_topic(path)["/scene"]]

    def link_end(k: int, name: str) -> tuple[float, float]:
        (_, end) = scenes[k][f"link/{name}"].lines[0].points
        return end.x, end.y

    def position(k: int, name: str) -> tuple[float, float]:
        return tuple(make_step(k, info).robots[NAMES.index(name)].state[:2])

    assert link_end(4, "follower2") == position(4, "follower1")
    assert not scenes[4]["desired/follower2"].texts
    for k in (5, 11):
        assert link_end(k, "follower2") == position(k, "leader")
        assert link_end(k, "follower1") == position(k, "follower2")
        ghost = scenes[k]["desired/follower2"]
        assert ghost.texts[0].text == "follower1 -> leader"
        reference = make_step(k, info).robots[2].reference
        label = ghost.texts[0].pose.position
        assert (label.x, label.y) == tuple(reference[:2])
    assert scenes[11]["desired/follower1"].texts[0].text == "follower2 -> follower2"


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="no signal masks here")
def test_a_step_is_written_with_sigint_and_sigterm_held_under_pythons_own_handler() -> None:
    """Under Python's default SIGINT handler ``signals_held`` masks SIGINT and SIGTERM for
    the block and restores the mask after it; under another handler (``formcli run``'s,
    which checks ``writing()``) it masks nothing."""
    from formcli.log.writer import signals_held, writing

    def mask() -> set:
        return set(signal.pthread_sigmask(signal.SIG_BLOCK, []))

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        before = mask()
        assert signal.SIGINT not in before and not writing()
        with signals_held():
            assert {signal.SIGINT, signal.SIGTERM} <= mask() and writing()
        assert mask() == before and not writing()
        signal.signal(signal.SIGINT, lambda *_: None)
        with signals_held():
            assert mask() == before and writing()
    finally:
        signal.signal(signal.SIGINT, previous)
