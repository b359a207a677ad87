"""Small protobuf and number helpers shared by the topic encoders."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from google.protobuf.timestamp_pb2 import Timestamp

_TWO_PI = 2.0 * math.pi


def timestamp(ns: int) -> Timestamp:
    """A protobuf ``Timestamp`` of ``ns`` nanoseconds."""
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def yaw(psi: float) -> Quaternion:
    """Unit quaternion of a rotation by ``psi`` (rad) about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(psi / 2.0), w=math.cos(psi / 2.0))


def color(rgba: tuple[float, float, float, float], alpha: float | None = None) -> Color:
    """A Foxglove ``Color`` of ``rgba``, with its alpha replaced by ``alpha`` when given."""
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3] if alpha is None else alpha)


def wrap(angle: float) -> float:
    """``angle`` (rad) wrapped to ``(-pi, pi]``, as :func:`formcli.records.wrap`."""
    return math.pi - (math.pi - angle) % _TWO_PI


def floats(values: Any) -> list[float]:
    """A vector as a list of Python floats (fast for float ndarrays)."""
    if isinstance(values, np.ndarray) and values.dtype == np.float64:
        return values.tolist()
    return np.asarray(values, dtype=float).tolist()


_ONE_BYTE = [bytes([value]) for value in range(0x80)]
"""The varints of 0..127 (one byte each: field keys, short lengths, counts)."""


def varint(value: int) -> bytes:
    """A non-negative integer as a protobuf varint."""
    if 0 <= value < 0x80:
        return _ONE_BYTE[value]
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def field_key(number: int, wire_type: int) -> bytes:
    """The key of protobuf field ``number`` with ``wire_type`` (0 varint, 1 64-bit, 2
    length-delimited)."""
    return varint(number << 3 | wire_type)


def length_delimited(number: int, payload: bytes) -> bytes:
    """Field ``number`` holding a message (or bytes) ``payload``: key, length, payload."""
    return field_key(number, 2) + varint(len(payload)) + payload


def string_field(number: int, text: str) -> bytes:
    """A proto3 string field as protobuf writes it: nothing for ``""``."""
    return length_delimited(number, text.encode("utf-8")) if text else b""
