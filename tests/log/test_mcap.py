"""Tests of formcli.log.mcap: the fast writer's records are byte for byte mcap's own."""

from __future__ import annotations

import io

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
