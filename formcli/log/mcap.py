"""A fast ``mcap.writer.Writer``: the messages of one step packed in one pass, same bytes.

Also :func:`schema_data`, the MCAP schema data of a protobuf message class.
"""

from __future__ import annotations

import io
import itertools
import struct
from typing import Any

from mcap.opcode import Opcode
from mcap.records import Channel
from mcap.writer import LIBRARY_IDENTIFIER, Writer
from mcap_protobuf.schema import build_file_descriptor_set

try:  # private to mcap: without it the writer uses mcap's own add_message
    from mcap._chunk_builder import ChunkBuilder
except ImportError:  # pragma: no cover - other mcap versions
    ChunkBuilder = None  # type: ignore[assignment,misc]


def schema_data(message_class: Any) -> bytes:
    """Serialized ``FileDescriptorSet`` of a protobuf message class (the MCAP schema data)."""
    return build_file_descriptor_set(message_class).SerializeToString()


_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
"""Opcode, record length, channel id, sequence, log time, publish time of an MCAP Message."""

_BUILDER_FIELDS = ("num_messages", "message_start_time", "message_end_time", "message_indices")
_STATISTICS_FIELDS = (
    "message_count",
    "message_start_time",
    "message_end_time",
    "channel_message_counts",
)


_INDEX_OPCODE = int(Opcode.MESSAGE_INDEX)
_ONE_ENTRY_INDEX = struct.Struct("<BQHIQQ")
"""Opcode, record length, channel id, entries' length, then one entry (log time, offset)."""


class _MessageIndex:
    """A chunk's index of one channel's messages, as ``mcap.records.MessageIndex`` holds it
    (``channel_id``, ``records``: ``(log time, offset)``), made cheaply (a per-robot log of
    10,000 robots makes one per channel and chunk, 20,000 a step: the dataclass took 1-2 us
    each) and written with one or two ``struct`` calls at once (same bytes as
    ``MessageIndex.write``, which writes a field at a time and seeks back to fill in the
    record's length)."""

    __slots__ = ("channel_id", "records")

    def __init__(self, channel_id: int, records: list[tuple[int, int]]) -> None:
        self.channel_id = channel_id
        self.records = records

    def write(self, stream: Any) -> None:
        n = len(self.records)
        if n == 1:  # (most of a large fleet's: one message of the channel in the chunk)
            ((log_time, offset),) = self.records
            stream.write(
                _ONE_ENTRY_INDEX.pack(_INDEX_OPCODE, 22, self.channel_id, 16, log_time, offset)
            )
            return
        header = struct.pack("<BQHI", _INDEX_OPCODE, 6 + n * 16, self.channel_id, n * 16)
        stream.write(
            header + struct.pack(f"<{2 * n}Q", *itertools.chain.from_iterable(self.records))
        )


class _PackedChannel(Channel):
    """``Channel`` whose record is packed once (:meth:`FastWriter.register_channels`): the
    summary section at ``finish`` writes those bytes again instead of packing it anew."""

    packed: bytes = b""

    def write(self, stream: Any) -> None:
        stream.write(self.packed)


def _channel_record(channel_id: int, schema_id: int, topic: str, encoding: str) -> bytes:
    """An MCAP Channel record without metadata, as ``Channel.write`` packs it."""
    body = b"".join(
        (
            struct.pack("<HHI", channel_id, schema_id, len(topic.encode())),
            topic.encode(),
            struct.pack("<I", len(encoding.encode())),
            encoding.encode(),
            b"\0\0\0\0",  # no metadata
        )
    )
    return struct.pack("<BQ", int(Opcode.CHANNEL), len(body)) + body


class FastWriter(Writer):
    """``mcap.writer.Writer`` with a cheap way to add the messages of one step.

    The library's ``add_message`` builds a record object and packs it field by field, and its
    message indexes pack one number at a time (together about 8 us a message);
    :meth:`add_messages` packs each record with one ``struct`` call and keeps the same
    statistics, chunk times and message indexes, so the file is byte for byte the same
    (``tests/log/test_writer.py`` checks it). It reaches into the writer's private state, so
    :meth:`start` checks that state and, when it is not as expected, :meth:`add_messages` uses
    the library's ``add_message``.
    """

    _fast = False

    def start(self, profile: str = "", library: str = LIBRARY_IDENTIFIER) -> None:
        super().start(profile=profile, library=library)
        builder = getattr(self, "_Writer__chunk_builder", None)
        stats = getattr(self, "_Writer__statistics", None)
        self._fast = (
            ChunkBuilder is not None
            and isinstance(builder, ChunkBuilder)
            and isinstance(getattr(builder.record_writer, "_buffer", None), io.BytesIO)
            and all(hasattr(builder, a) for a in _BUILDER_FIELDS)
            and all(hasattr(stats, a) for a in _STATISTICS_FIELDS)
            and isinstance(getattr(self, "_Writer__chunk_size", None), int)
            and callable(getattr(self, "_Writer__finalize_chunk", None))
        )

    def register_channels(self, channels: list[tuple[str, str, int]]) -> list[int]:
        """``register_channel`` of every ``(topic, message encoding, schema id)`` (no
        metadata), the same records in the same places (chunks end after the channel that
        fills one, as the library's do), each packed once: a 10,000-robot log has 20,005
        channels, which the library's packing took 0.6-0.9 s to register and again to close.
        Returns the channel ids."""
        if not self._fast:
            return [
                self.register_channel(topic=t, message_encoding=e, schema_id=s)
                for t, e, s in channels
            ]
        known = self._Writer__channels  # type: ignore[attr-defined]
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        chunk_size = self._Writer__chunk_size  # type: ignore[attr-defined]
        ids = []
        for topic, encoding, schema_id in channels:
            channel_id = len(known) + 1
            channel = _PackedChannel(
                id=channel_id,
                topic=topic,
                message_encoding=encoding,
                schema_id=schema_id,
                metadata={},
            )
            channel.packed = _channel_record(channel_id, schema_id, topic, encoding)
            known[channel_id] = channel
            stats.channel_count += 1
            builder = self._Writer__chunk_builder  # type: ignore[attr-defined]
            builder.record_writer._buffer.write(channel.packed)
            if builder.record_writer._buffer.tell() > chunk_size:
                self._Writer__finalize_chunk()  # type: ignore[attr-defined]
            ids.append(channel_id)
        return ids

    def add_messages(self, messages: list[tuple[int, int, bytes]], log_time: int) -> None:
        """Add messages ``(channel id, sequence, data)`` with log and publish time ``log_time``."""
        if not self._fast:
            for channel_id, sequence, data in messages:
                self.add_message(
                    channel_id=channel_id,
                    log_time=log_time,
                    data=data,
                    publish_time=log_time,
                    sequence=sequence,
                )
            return
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        builder = self._Writer__chunk_builder  # type: ignore[attr-defined]
        chunk_size = self._Writer__chunk_size  # type: ignore[attr-defined]
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.message_count += len(messages)
        counts = stats.channel_message_counts
        pack = _MESSAGE_HEADER.pack
        opcode = int(Opcode.MESSAGE)
        for channel_id, sequence, data in messages:
            counts[channel_id] += 1
            if builder.num_messages == 0 or log_time < builder.message_start_time:
                builder.message_start_time = log_time
            if log_time > builder.message_end_time:
                builder.message_end_time = log_time
            index = builder.message_indices.get(channel_id)
            if index is None:
                index = builder.message_indices[channel_id] = _MessageIndex(
                    channel_id=channel_id, records=[]
                )
            buffer = builder.record_writer._buffer  # a new buffer after each chunk
            index.records.append((log_time, buffer.tell()))
            builder.num_messages += 1
            buffer.write(pack(opcode, 22 + len(data), channel_id, sequence, log_time, log_time))
            buffer.write(data)
            if buffer.tell() > chunk_size:  # as the library: a chunk ends after the message
                self._Writer__finalize_chunk()  # type: ignore[attr-defined]
