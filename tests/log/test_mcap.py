"""Tests of formcli.log.mcap: the fast writer's records are byte for byte mcap's own."""

from __future__ import annotations

import io

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from formcli.log.mcap import FastWriter


def _written(fast: bool, channels: int) -> bytes:
    out = io.BytesIO()
    writer = (FastWriter if fast else Writer)(
        out, chunk_size=4096, compression=CompressionType.ZSTD
    )
    writer.start(profile="", library="test")
    schema = writer.register_schema(name="s", encoding="protobuf", data=b"\x01\x02")
    topics = [(f"/robots/r{i}/state", "protobuf", schema) for i in range(channels)]
    if fast:
        ids = writer.register_channels(topics)
        writer.add_messages([(i, 7, b"abc" * (i % 5)) for i in ids], 1_000)
    else:
        ids = [writer.register_channel(t, e, s) for t, e, s in topics]
        for i in ids:
            writer.add_message(i, log_time=1_000, data=b"abc" * (i % 5), publish_time=1_000,
                               sequence=7)  # fmt: skip
    assert ids == list(range(1, channels + 1))
    writer.finish()
    return out.getvalue()


def test_channels_registered_at_once_are_mcaps_records_in_mcaps_chunks() -> None:
    # channels that fill several chunks (4 KiB): the chunks end where the library's do
    fast, plain = _written(True, 600), _written(False, 600)
    assert len(plain) > 3 * 4096 and fast == plain


def test_steps_of_messages_of_any_size_are_mcaps_records_in_mcaps_chunks() -> None:
    # several steps, each a call: sizes from empty to larger than a chunk, a channel twice in
    # one step, so chunks end inside a step, at its last message and after one message alone
    sizes = [0, 1, 30, 700, 5000, 3, 4096, 64, 2, 1500, 9000, 11]

    def written(fast: bool) -> bytes:
        out = io.BytesIO()
        writer = (FastWriter if fast else Writer)(
            out, chunk_size=4096, compression=CompressionType.ZSTD
        )
        writer.start(profile="", library="test")
        schema = writer.register_schema(name="s", encoding="protobuf", data=b"\x01")
        ids = [writer.register_channel(f"/c{i}", "protobuf", schema) for i in range(5)]
        for step in range(40):
            messages = [
                (ids[(step + k) % 5] if k != 3 else ids[0], step * 10 + k,
                 bytes([k]) * sizes[(step * 7 + k) % len(sizes)])
                for k in range(1 + step % 9)
            ]  # fmt: skip
            if fast:
                writer.add_messages(messages, 1_000 * step)
            else:
                for channel_id, sequence, data in messages:
                    writer.add_message(channel_id, log_time=1_000 * step, data=data,
                                       publish_time=1_000 * step, sequence=sequence)  # fmt: skip
        writer.finish()
        return out.getvalue()

    fast, plain = written(True), written(False)
    assert fast == plain
    statistics = make_reader(io.BytesIO(plain)).get_summary().statistics
    assert statistics.chunk_count > 10 and statistics.message_count == sum(
        1 + step % 9 for step in range(40)
    )
