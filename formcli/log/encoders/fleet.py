"""Encoder of the fleet layout (``log: {layout: fleet}``): one ``formcli.FleetStep`` a step
on ``/fleet`` with every robot's state, command and solver report as arrays, and one
``foxglove.SceneUpdate`` a step on ``/scene`` with every robot in it.

Entry ``i`` of every array is robot ``i`` of the run info (the scenario's file order, the
``robots`` list of the ``formcli.run`` metadata), whatever the step's control order. The
fields, names and units are those of the per-robot records (:mod:`formcli.log.schema`), so
``/fleet.tau_r[3]`` in Foxglove's Plot panel is ``/robots/<robots[3]>/state.tau_r`` of the
per-robot layout.

``/scene`` (every step) holds two entities in ``world``, ``fleet/leaders`` (orange) and
``fleet/followers`` (blue): a line list with one segment per robot, from its position
``BODY_SIZE[0]`` along its heading, so a fleet of 10,000 robots is two entities, not 10,000.
``/scene/static`` holds the obstacles and the reference path as in the per-robot layout, not
the bodies (they are frame-locked to the per-robot ``/tf`` frames, which this layout does not
write); a moving circle is not drawn.
"""

from __future__ import annotations

import struct

import numpy as np
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor_pb2 import FieldDescriptorProto
from google.protobuf.timestamp_pb2 import Timestamp

from formcli.log import schema as log_schema
from formcli.log.encoders.columns import FleetColumns, StepColumns
from formcli.log.encoders.primitives import color, field_key, length_delimited, varint, yaw
from formcli.log.encoders.records import _RAD_TO_DEG, angle_error_deg
from formcli.log.encoders.scene import _FOLLOWER_COLOR, _LEADER_COLOR, BODY_SIZE
from formcli.log.topics import WORLD_FRAME
from formcli.records import RunInfo, StepRecord

FLEET_TOPIC = "/fleet"
"""The fleet layout's topic of ``formcli.FleetStep``."""

SEGMENT_THICKNESS = 0.06
"""Width of a robot's heading segment on ``/scene`` (m)."""


def _kind(field_type: int) -> str:
    if field_type == FieldDescriptorProto.TYPE_DOUBLE:
        return "double"
    return "string" if field_type == FieldDescriptorProto.TYPE_STRING else "count"


_FIELDS = [
    (name, number, _kind(kind))
    for number, (name, kind) in enumerate(log_schema.FLEET_STEP_FIELDS, start=1)
]
"""(name, field number, "double" | "count" | "string") of ``formcli.FleetStep``."""

_DOUBLE_FIELDS = [name for name, _, kind in _FIELDS[2:] if kind == "double"]
"""The repeated double fields of ``formcli.FleetStep``, in field order."""

_PACKED_KEYS = {number: field_key(number, 2) for _, number, _ in _FIELDS}
"""Each field's key as a packed repeated field (wire type 2)."""

_STEP_KEY, _TIME_KEY = field_key(1, 0), field_key(2, 1)
"""The keys of ``step`` (varint) and ``time`` (64-bit)."""

_ROW = {name: row for row, name in enumerate(_DOUBLE_FIELDS)}
"""Each double field's row in :func:`_double_rows`'s block."""

_STATE_ROWS = [_ROW[name] for name in ("x", "y", "psi")]
_SLACK_ROWS = [
    _ROW[name]
    for name in ("speed_slack_mps", "turn_slack_radps", "robots_slack_m", "obstacles_slack_m")
]
"""The rows of the safety slacks, which read 0.0 (not NaN) for a robot the step lacks."""


def _double_rows(c: FleetColumns, block: np.ndarray) -> np.ndarray:
    """The step's double fields (rows in field order, robots in the step's order) written
    into ``block`` (F, S): each column copied or computed by one numpy call into its row,
    ``robot_step_fields``'s arithmetic in its order (the same numbers to the bit)."""
    for name, values in (
        ("x", c.state[:, 0]),
        ("y", c.state[:, 1]),
        ("psi", c.state[:, 2]),
        ("u", c.state[:, 3]),
        ("omega", c.state[:, 4]),
        ("tau_r", c.torque[:, 0]),
        ("tau_l", c.torque[:, 1]),
        ("ref_x", c.reference[:, 0]),
        ("ref_y", c.reference[:, 1]),
        ("ref_psi", c.reference[:, 2]),
        ("distance", c.distance),
        ("desired_distance", c.desired_distance),
        ("residual", c.residual),
        ("speed_slack_mps", c.speed_slack),
        ("turn_slack_radps", c.turn_slack),
        ("robots_slack_m", c.robots_slack),
        ("obstacles_slack_m", c.obstacles_slack),
    ):
        block[_ROW[name]] = values
    with np.errstate(invalid="ignore"):  # (NaN and inf are logged as they are)
        np.subtract(c.distance, c.desired_distance, out=block[_ROW["distance_error"]])
        np.multiply(c.angle, _RAD_TO_DEG, out=block[_ROW["angle_deg"]])
        np.multiply(c.desired_angle, _RAD_TO_DEG, out=block[_ROW["desired_angle_deg"]])
        angle_error_deg(c.angle, c.desired_angle, out=block[_ROW["angle_error_deg"]])
        error = block[_ROW["tracking_error"]]
        np.hypot(c.state[:, 0] - c.reference[:, 0], c.state[:, 1] - c.reference[:, 1], out=error)
        np.multiply(c.solve_time, 1e3, out=block[_ROW["solve_time_ms"]])
    return block


def _packed(number: int, payload: bytes) -> bytes:
    """A packed repeated field (wire type 2): what protobuf writes for a proto3 repeated
    number, built from the array's bytes at once instead of one Python float at a time."""
    return _PACKED_KEYS[number] + varint(len(payload)) + payload if payload else b""


def _varints(values: np.ndarray) -> bytes:
    """Non-negative integers (bools, counts) as consecutive varints."""
    if values.dtype == np.bool_:  # (each a one-byte varint, 0 or 1)
        return values.view(np.uint8).tobytes()
    values = values.astype(np.uint64)
    if not values.size or int(values.max()) < 0x80:
        return values.astype(np.uint8).tobytes()
    return b"".join(varint(int(v)) for v in values.tolist())


def _strings(number: int, values: list[str]) -> bytes:
    """A repeated string field: one length-delimited record per entry (a fleet has a few
    distinct strings: each is encoded once)."""
    key = field_key(number, 2)
    records = {}
    for text in set(values):
        data = text.encode("utf-8")
        records[text] = key + varint(len(data)) + data
    return b"".join(map(records.__getitem__, values))


_POINT = np.dtype(
    [("key", "u1"), ("size", "u1"), ("kx", "u1"), ("x", "<f8"), ("ky", "u1"), ("y", "<f8")]
    + [("kz", "u1"), ("z", "<f8")]
)
"""One ``foxglove.Point3`` as a ``LinePrimitive.points`` entry on the wire (29 bytes, no
padding): key of field 5 (length-delimited), length 27, then x, y, z each as key and double."""

_POINTS_FIELD = LinePrimitive.DESCRIPTOR.fields_by_name["points"].number
_LINES_FIELD = SceneEntity.DESCRIPTOR.fields_by_name["lines"].number
_ENTITIES_FIELD = 2  # foxglove.SceneUpdate.entities
_TIMESTAMP_FIELD = SceneEntity.DESCRIPTOR.fields_by_name["timestamp"].number


def points_bytes(x: np.ndarray, y: np.ndarray, z: float) -> bytes:
    """``LinePrimitive.points`` entries of the points ``(x[i], y[i], z)`` as protobuf
    writes them (every coordinate written, zeros too: the same values for any reader),
    packed by numpy at once instead of one ``Point3`` object per point."""
    return _points(x, y, z).tobytes()


def _points(x: np.ndarray, y: np.ndarray, z: float) -> np.ndarray:
    """:func:`points_bytes`'s entries as an array of ``_POINT`` shaped as ``x``."""
    out = np.empty(np.shape(x), _POINT)
    out["key"] = _POINTS_FIELD << 3 | 2
    out["size"] = _POINT.itemsize - 2
    out["kx"], out["ky"], out["kz"] = 0x09, 0x11, 0x19  # fields 1-3, 64-bit
    out["x"], out["y"], out["z"] = x, y, z
    return out


def _rows(indices: np.ndarray) -> slice | np.ndarray:
    """``indices`` (sorted) as the slice they make when they are consecutive, else as they
    are."""
    if indices.size and indices[-1] - indices[0] == indices.size - 1:
        return slice(int(indices[0]), int(indices[-1]) + 1)
    return indices


class FleetEncoder:
    """The ``/fleet`` and ``/scene`` messages of one run in the fleet layout.

    Parameters
    ----------
    info : RunInfo
        The run: its robots give the order of the arrays.
    """

    def __init__(self, info: RunInfo) -> None:
        self.names = [r.name for r in info.robots]
        self.reader = StepColumns(self.names)
        self._leaders = np.array([r.leader is None for r in info.robots], dtype=bool)
        self._entities = []  # per entity: its fields but the time stamp and the line, and
        # the line's fields but the points, serialized once
        kinds = (("fleet/leaders", _LEADER_COLOR), ("fleet/followers", _FOLLOWER_COLOR))
        for entity_id, rgba in kinds:
            entity = SceneEntity(id=entity_id, frame_id=WORLD_FRAME)
            line = LinePrimitive(
                type=LinePrimitive.LINE_LIST,
                pose=Pose(position=Vector3(), orientation=yaw(0.0)),
                thickness=SEGMENT_THICKNESS,
                scale_invariant=False,
                color=color(rgba),
            )
            self._entities.append((entity.SerializeToString(), line.SerializeToString()))
        self._last_texts: dict[int, tuple[list[str], bytes]] = {}  # field -> values, bytes
        self._block = np.empty((len(_DOUBLE_FIELDS), 0), "<f8")  # the step's doubles, kept
        # every robot's segment (its position, then its tip) as ``/scene`` writes it, the
        # keys and the height written once: a step writes the coordinates alone
        self._ends = _points(
            np.zeros((len(self.names), 2)), np.zeros((len(self.names), 2)), _SEGMENT_Z
        )
        # the leaders' and the followers' rows of it when every robot is shown (a slice
        # when they are consecutive, as they are in a run info: a view, not a copy)
        self._groups = tuple(
            _rows(np.flatnonzero(kind)) for kind in (self._leaders, ~self._leaders)
        )

    def order(self, step: StepRecord) -> np.ndarray:
        """Where each robot of ``step`` goes in the arrays (``StepColumns.order``)."""
        return self.reader.order(step)

    def columns(self, step: StepRecord) -> FleetColumns:
        """The step's robots as arrays (``StepColumns.columns``)."""
        return self.reader.columns(step)

    def encode(
        self, step: StepRecord, seconds: int, nanos: int, columns: FleetColumns | None = None
    ) -> tuple[bytes, bytes]:
        """The ``/fleet`` and ``/scene`` messages of ``step`` (its log time ``seconds`` s and
        ``nanos`` ns), from its :meth:`columns` (read here when not given). Robots the step
        lacks (never in formcli's own steps) read as NaN, status ``""``."""
        c = self.columns(step) if columns is None else columns
        count = len(self.names)
        block = self._block
        if block.shape[1] != count:
            block = self._block = np.empty((len(_DOUBLE_FIELDS), count), "<f8")
        if c.at is self.reader.run_order:  # (the step's order is the run's: no copy)
            _double_rows(c, block)
        else:  # robots the step lacks: NaN, their slacks 0.0 (as in_run_order fills them)
            block[...] = np.nan
            block[_SLACK_ROWS] = 0.0
            block[:, c.at] = _double_rows(c, np.empty((len(_DOUBLE_FIELDS), len(c.at))))
        column = self.reader.in_run_order
        texts = self.reader.texts_in_run_order
        counts = {
            "converged": column(c.converged, c.at, 0),
            "iterations": column(c.iterations, c.at, 0),
        }
        strings = {"status": texts(c.status, c.at), "policy": texts(c.policy, c.at)}
        out = [self._header(step.index, step.time)]
        # every double field's payload is a row of the block (a packed field of n doubles
        # is its key, 8 n, the n doubles): the join copies them, once
        rows = memoryview(block.reshape(-1).view(np.uint8)) if count else None
        width = 8 * count
        length = varint(width)
        row = 0
        for name, number, kind in _FIELDS[2:]:
            if kind == "double":
                if rows is not None:
                    out += (_PACKED_KEYS[number], length, rows[row * width : (row + 1) * width])
                row += 1
            elif kind == "count":
                out.append(_packed(number, _varints(counts[name])))
            else:
                out.append(self._texts(number, strings[name]))
        state = block[_STATE_ROWS]  # (x, y, psi of every robot, run order)
        return b"".join(out), self._scene_of(state[0], state[1], state[2], seconds, nanos)

    @staticmethod
    def _header(index: int, time: float) -> bytes:
        """The message's ``step`` and ``time`` fields, both always written."""
        return _STEP_KEY + varint(int(index)) + _TIME_KEY + struct.pack("<d", time)

    def _texts(self, number: int, values: list[str]) -> bytes:
        """:func:`_strings` of field ``number``, the last step's bytes when its values are the
        same (statuses and policies seldom change: comparing them costs a tenth of encoding
        them)."""
        last = self._last_texts.get(number)
        if last is not None and last[0] == values:
            return last[1]
        data = _strings(number, values)
        self._last_texts[number] = (list(values), data)
        return data

    def _scene_of(
        self, x: np.ndarray, y: np.ndarray, psi: np.ndarray, seconds: int, nanos: int
    ) -> bytes:
        """``/scene``: every robot's heading segment, leaders and followers apart, its bytes
        put together here (the entities' fixed fields serialized once, the points packed by
        numpy as :func:`points_bytes` packs them, into one array kept between steps)."""
        ends = self._ends
        ends["x"][:, 0] = x
        ends["y"][:, 0] = y
        ends["x"][:, 1] = x + BODY_SIZE[0] * np.cos(psi)
        ends["y"][:, 1] = y + BODY_SIZE[0] * np.sin(psi)
        groups = self._groups
        shown = np.isfinite(x) & np.isfinite(y) & np.isfinite(psi)
        if not shown.all():
            groups = (np.flatnonzero(self._leaders & shown), np.flatnonzero(~self._leaders & shown))
        stamp = length_delimited(
            _TIMESTAMP_FIELD, Timestamp(seconds=seconds, nanos=nanos).SerializeToString()
        )
        out = []
        for (entity, line), rows in zip(self._entities, groups, strict=True):
            body = stamp + entity + length_delimited(_LINES_FIELD, line + ends[rows].tobytes())
            out.append(length_delimited(_ENTITIES_FIELD, body))
        return b"".join(out)


_SEGMENT_Z = 0.05
"""Height of the heading segments on ``/scene`` (m)."""
