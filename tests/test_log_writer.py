"""Tests of formcli.log_writer: file layout, topics, schemas, times, metadata, publishing."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from log_records import DT, make_info, make_step
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from formcli.log_writer import RunLogWriter, partial_path
from formcli.records import RunInfo, RunSummary


def write_log(path: Path, n: int = 12, status: str = "completed", **kw: object) -> RunInfo:
    info = make_info(n)
    w = RunLogWriter(path, info, **kw)
    for k in range(n):
        w.write_step(make_step(k, info))
    w.close(RunSummary(status=status, steps=n, message="done"))
    return info


def decoded(path: Path, topic: str) -> list:
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic])]


def test_topics_and_schemas(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = write_log(path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    expected = {"/tf": "foxglove.FrameTransforms", "/scene": "foxglove.SceneUpdate"}
    for r in info.robots:
        expected[f"/robots/{r.name}/state"] = "formcli.RobotStep"
        expected[f"/robots/{r.name}/solver"] = "formcli.SolverStep"
    assert topics == expected
    assert {c.message_encoding for c in summary.channels.values()} == {"protobuf"}
    assert {s.encoding for s in summary.schemas.values()} == {"protobuf"}
    counts = summary.statistics.channel_message_counts
    assert set(counts.values()) == {12}


def test_log_times_are_simulation_ns(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path)
    for topic in ("/robots/follower1/state", "/tf", "/scene"):
        msgs = decoded(path, topic)
        assert [m.log_time for m, _ in msgs] == [round(k * DT * 1e9) for k in range(12)]
        assert all(m.publish_time == m.log_time for m, _ in msgs)


def test_tf_and_scene(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_log(path)
    info = make_info()
    step = make_step(3, info)
    _, tf = decoded(path, "/tf")[3]
    assert [t.child_frame_id for t in tf.transforms] == ["leader", "follower1", "follower2"]
    t1 = tf.transforms[1]
    x, y, psi = step.robots[1].state[:3]
    assert t1.parent_frame_id == "world"
    assert (t1.translation.x, t1.translation.y, t1.translation.z) == (x, y, 0.0)
    assert t1.rotation.z == pytest.approx(math.sin(psi / 2))
    assert t1.rotation.w == pytest.approx(math.cos(psi / 2))
    assert t1.timestamp.seconds * 10**9 + t1.timestamp.nanos == round(3 * DT * 1e9)

    _, scene = decoded(path, "/scene")[3]
    entities = {e.id: e for e in scene.entities}
    assert set(entities) == {
        "robot/leader",
        "robot/follower1",
        "robot/follower2",
        "reference/leader",
        "reference/follower1",
        "reference/follower2",
        "link/follower1",
        "link/follower2",
    }
    assert all(e.frame_id == "world" for e in scene.entities)
    body = entities["robot/follower1"]
    assert len(body.cubes) == 1 and len(body.arrows) == 1
    assert (body.cubes[0].pose.position.x, body.cubes[0].pose.position.y) == (x, y)
    assert body.cubes[0].size.x == pytest.approx(0.2)
    line = entities["link/follower2"].lines[0]
    f2, f1 = step.robots[2].state, step.robots[1].state
    assert [(p.x, p.y) for p in line.points] == [(f2[0], f2[1]), (f1[0], f1[1])]
    ref = entities["reference/leader"].spheres[0].pose.position
    assert (ref.x, ref.y) == tuple(step.robots[0].reference[:2])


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
    assert meta["formcli.versions"] == info.versions
    assert meta["formcli.result"] == {"status": "completed", "steps": "12", "message": "done"}
    assert [(a.name, a.media_type, a.data) for a in attachments] == [
        ("scenario.yaml", "application/yaml", info.scenario_text.encode())
    ]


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


def test_deterministic_bytes(tmp_path: Path) -> None:
    info = make_info()
    blobs = []
    for name in ("a.mcap", "b.mcap"):
        with RunLogWriter(tmp_path / name, info) as w:
            for k in range(12):
                w.write_step(make_step(k, info, solve_time=0.002))
            w.close(RunSummary("completed", 12))
        blobs.append((tmp_path / name).read_bytes())
    assert blobs[0] == blobs[1]
