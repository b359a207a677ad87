"""MCAP files written by "another program": formcli's metadata and topics, mcap's own writer
(no compression), and optionally a corrupt message, a foreign schema or odd metadata."""

from __future__ import annotations

from pathlib import Path

from google.protobuf import descriptor_pb2
from log_records import make_info, make_step
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from formcli.log.encoders import StepEncoder, run_metadata
from formcli.log.mcap import schema_data
from formcli.log.topics import RUN_METADATA, sim_ns


def foreign_schema(
    name: str = "formcli.RobotStep",
    fields: tuple[str, ...] = ("step",),
    kind: int = descriptor_pb2.FieldDescriptorProto.TYPE_INT64,
) -> bytes:
    """A ``FileDescriptorSet`` of a message ``name`` with ``fields`` all of type ``kind``."""
    package, _, message = name.rpartition(".")
    proto = descriptor_pb2.FileDescriptorProto(name="foreign.proto", package=package)
    msg = proto.message_type.add(name=message)
    for number, field in enumerate(fields, start=1):
        msg.field.add(
            name=field,
            number=number,
            type=kind if field != "step" else descriptor_pb2.FieldDescriptorProto.TYPE_INT64,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
        )
    return descriptor_pb2.FileDescriptorSet(file=[proto]).SerializeToString()


def write_foreign_log(
    path: Path,
    n: int = 10,
    corrupt: set[tuple[str, int]] = frozenset(),
    state_schema: bytes | None = None,
    metadata: dict[str, str] | None = None,
) -> Path:
    """``n`` steps of :func:`log_records.make_step`; messages ``(topic, step)`` in ``corrupt``
    get bytes that are not protobuf; ``state_schema`` replaces the schema of every
    ``/robots/<name>/state`` channel; ``metadata`` entries override ``formcli.run``'s."""
    info = make_info(n)
    encoder = StepEncoder(info)
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        run = run_metadata(info, None)
        run.update(metadata or {})
        w.add_metadata(RUN_METADATA, run)
        schemas: dict[str, int] = {}
        channels = {}
        for topic, cls in encoder.channels():
            data = schema_data(cls)
            name = cls.DESCRIPTOR.full_name
            if state_schema is not None and topic.endswith("/state"):
                data, name = state_schema, "formcli.RobotStep"
                key = "foreign"
            else:
                key = name
            if key not in schemas:
                schemas[key] = w.register_schema(name, SchemaEncoding.Protobuf, data)
            channels[topic] = w.register_channel(topic, MessageEncoding.Protobuf, schemas[key])
        for k in range(n):
            for topic, data in encoder.encode(make_step(k, info)):
                if (topic, k) in corrupt:
                    data = b"\xff\xff\xff\xff"
                elif state_schema is not None and topic.endswith("/state"):
                    data = b"\x08" + bytes([k])  # step = k in the foreign message
                t = sim_ns(k * 0.05)
                w.add_message(channels[topic], t, data, t)
        w.finish()
    return path
