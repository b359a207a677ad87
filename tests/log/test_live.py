"""formcli.log.live.LiveServer: a WebSocket client connects and gets the log's channels and data."""

from __future__ import annotations

import base64
import json
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from log_records import make_info, make_step
from mcap.reader import make_reader
from paths import PAPER
from websockets.exceptions import WebSocketException
from websockets.sync.client import connect

from formcli.log.live import SUBPROTOCOLS, LiveServer
from formcli.log.writer import RunLogWriter

# the SDK's name for the Foxglove WebSocket protocol first, the older name second
OFFERED = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def receive_json(ws, op: str, timeout: float = 5.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        frame = ws.recv(timeout=timeout)
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == op:
                return message
    raise AssertionError(f"no {op} message")


def receive_data(
    ws, count: int, subscriptions: set[int] | None = None, timeout: float = 5.0
) -> list[tuple[int, int, bytes]]:
    """``count`` message-data frames (subscription id, timestamp ns, payload) of the given
    subscriptions (default: any)."""
    out = []
    deadline = time.monotonic() + timeout
    while len(out) < count and time.monotonic() < deadline:
        frame = ws.recv(timeout=timeout)
        if isinstance(frame, bytes) and frame[0] == 0x01:  # message data
            subscription, timestamp = struct.unpack_from("<IQ", frame, 1)
            if subscriptions is None or subscription in subscriptions:
                out.append((subscription, timestamp, frame[13:]))
    assert len(out) == count, out
    return out


def message_class(channel: dict):
    """The channel's message class, built from the schema the server advertised."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


@pytest.fixture
def info():
    return make_info(5, scenario_text=PAPER.read_text())


def test_client_connects_and_gets_the_logs_channels(tmp_path: Path, info) -> None:
    log = tmp_path / "run.mcap"
    with RunLogWriter(log, info):
        pass
    with log.open("rb") as f:
        summary = make_reader(f).get_summary()
    in_log = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}

    with LiveServer(info, port=0) as live:
        assert live.url == f"ws://127.0.0.1:{live.port}" and live.port > 0
        with connect(live.url, subprotocols=OFFERED, open_timeout=5) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            server_info = receive_json(ws, "serverInfo")
            assert "time" in server_info["capabilities"]
            assert "protobuf" in server_info["supportedEncodings"]
            advertised = {c["topic"]: c for c in receive_json(ws, "advertise")["channels"]}
            while len(advertised) < len(in_log):  # the server may advertise in batches
                more = receive_json(ws, "advertise")["channels"]
                advertised.update({c["topic"]: c for c in more})
            assert set(advertised) == set(in_log)
            for topic, channel in advertised.items():
                assert channel["encoding"] == "protobuf"
                assert channel["schemaEncoding"] == "protobuf"
                assert channel["schemaName"] == in_log[topic].name
                assert base64.b64decode(channel["schema"]) == in_log[topic].data

            topics = ["/robots/follower1/state", "/scene/static", "/scene"]
            subs = [{"id": i, "channelId": advertised[t]["id"]} for i, t in enumerate(topics)]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            static = receive_data(ws, 1)  # sent to a new subscriber of the static scene
            assert static[0][:2] == (1, 0)
            scene_class = message_class(advertised["/scene/static"])
            ids = {e.id for e in scene_class.FromString(static[0][2]).entities}
            assert {"robot/leader", "robot/follower1", "path/leader"} <= ids

            steps = [make_step(k, info) for k in range(3)]
            for step in steps:
                live.publish(step)
            data = receive_data(ws, 6, {0, 2})  # the static scene may come again: skipped
            state_class = message_class(advertised["/robots/follower1/state"])
            states = [(ts, state_class.FromString(p)) for sub, ts, p in data if sub == 0]
            assert [ts for ts, _ in states] == [0, 50_000_000, 100_000_000]  # simulation ns
            for (_, msg), step in zip(states, steps, strict=True):
                assert msg.x == step.robots[1].state[0] and msg.step == step.index
            scenes = [p for sub, _, p in data if sub == 2]
            assert len(scenes) == 3 and "link/follower1" in {
                e.id for e in scene_class.FromString(scenes[-1]).entities
            }


def test_close_stops_the_server(info) -> None:
    live = LiveServer(info, port=0)
    url = live.url
    live.close()
    live.close()  # idempotent
    assert live.closed
    with pytest.raises(RuntimeError, match="closed"):
        live.publish(make_step(0, info))
    # Nothing serves the URL any more. The port is free again: on a busy machine another
    # socket may take it (or the client's own ephemeral port may be the same and connect to
    # itself), which fails the handshake instead of refusing the connection; a server still
    # running would complete it.
    with pytest.raises((OSError, WebSocketException)):
        connect(url, subprotocols=OFFERED, open_timeout=2).close()


def test_a_port_in_use_raises(info) -> None:
    with LiveServer(info, port=0) as live:
        with pytest.raises(RuntimeError, match="bind"):
            LiveServer(info, port=live.port)


def test_speed_paces_publishing(info) -> None:
    steps = [make_step(k, info) for k in range(5)]  # 0.2 s of simulation
    with LiveServer(info, port=0, speed=4.0) as live:
        start = time.monotonic()
        for step in steps:
            live.publish(step)
        elapsed = time.monotonic() - start
    assert elapsed >= 0.2 / 4.0  # paced: 0.2 s of simulation at 4x takes at least 0.05 s
    with pytest.raises(ValueError, match="speed"):
        LiveServer(info, port=0, speed=0.0)


def test_formcli_run_live_serves_the_run(tmp_path: Path) -> None:
    out = tmp_path / "live.mcap"
    command = [sys.executable, "-m", "formcli.cli.main", "run", str(PAPER), "--out", str(out)]
    command += ["--steps", "120", "--live", "--live-port", "0", "--live-speed", "2"]
    process = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        url = None
        deadline = time.monotonic() + 60
        while url is None and time.monotonic() < deadline:
            line = process.stderr.readline()
            found = re.search(r"ws://127\.0\.0\.1:\d+", line)
            url = found[0] if found else None
        assert url, "formcli run --live did not print its address"
        with connect(url, subprotocols=OFFERED, open_timeout=5) as ws:
            receive_json(ws, "serverInfo")
            topics: set[str] = set()
            while "/robots/leader/state" not in topics:  # advertised in one or more batches
                topics |= {c["topic"] for c in receive_json(ws, "advertise")["channels"]}
        assert process.wait(timeout=60) == 0
    finally:
        process.kill()
        process.wait()
    assert out.exists()
