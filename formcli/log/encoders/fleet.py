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

import math
import struct

import numpy as np
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor_pb2 import FieldDescriptorProto

from formcli.log import schema as log_schema
from formcli.log.encoders.primitives import color, yaw
from formcli.log.encoders.scene import _FOLLOWER_COLOR, _LEADER_COLOR, BODY_SIZE
from formcli.log.topics import WORLD_FRAME
from formcli.records import RunInfo, StepRecord, wrap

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


def _varint(value: int) -> bytes:
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _key(number: int, wire_type: int) -> bytes:
    return _varint(number << 3 | wire_type)


def _packed(number: int, payload: bytes) -> bytes:
    """A packed repeated field (wire type 2): what protobuf writes for a proto3 repeated
    number, built from the array's bytes at once instead of one Python float at a time."""
    return _key(number, 2) + _varint(len(payload)) + payload if payload else b""


def _varints(values: np.ndarray) -> bytes:
    """Non-negative integers (bools, counts) as consecutive varints."""
    values = values.astype(np.uint64)
    if not values.size or int(values.max()) < 0x80:
        return values.astype(np.uint8).tobytes()
    return b"".join(_varint(int(v)) for v in values.tolist())


def _strings(number: int, values: list[str]) -> bytes:
    """A repeated string field: one length-delimited record per entry."""
    key = _key(number, 2)
    cache: dict[str, bytes] = {}
    out = []
    for text in values:
        record = cache.get(text)
        if record is None:
            data = text.encode("utf-8")
            record = cache[text] = key + _varint(len(data)) + data
        out.append(record)
    return b"".join(out)


class FleetEncoder:
    """The ``/fleet`` and ``/scene`` messages of one run in the fleet layout.

    Parameters
    ----------
    info : RunInfo
        The run: its robots give the order of the arrays.
    """

    def __init__(self, info: RunInfo) -> None:
        self.names = [r.name for r in info.robots]
        self._index = {name: i for i, name in enumerate(self.names)}
        self._leaders = np.array([r.leader is None for r in info.robots], dtype=bool)
        self._scene = SceneUpdate()
        self._lines = []
        kinds = (("fleet/leaders", _LEADER_COLOR), ("fleet/followers", _FOLLOWER_COLOR))
        for entity_id, rgba in kinds:
            entity = self._scene.entities.add(id=entity_id, frame_id=WORLD_FRAME)
            self._lines.append(
                (
                    entity,
                    entity.lines.add(
                        type=LinePrimitive.LINE_LIST,
                        pose=Pose(position=Vector3(), orientation=yaw(0.0)),
                        thickness=SEGMENT_THICKNESS,
                        scale_invariant=False,
                        color=color(rgba),
                    ),
                )
            )

    def order(self, step: StepRecord) -> np.ndarray:
        """Where each robot of ``step`` goes in the arrays (its index in the run info).

        Raises
        ------
        KeyError
            A robot of the step is not in the run info.
        """
        index = self._index
        try:
            return np.fromiter((index[r.name] for r in step.robots), np.int64, len(step.robots))
        except KeyError as exc:
            raise KeyError(f"robot {exc.args[0]!r} is not in the run info") from None

    def encode(self, step: StepRecord, seconds: int, nanos: int) -> tuple[bytes, bytes]:
        """The ``/fleet`` and ``/scene`` messages of ``step`` (its log time ``seconds`` s and
        ``nanos`` ns). Robots the step lacks (never in formcli's own steps) read as NaN,
        status ``""``."""
        robots = step.robots
        count = len(self.names)
        at = self.order(step)

        def column(values: list, fill: float = math.nan) -> np.ndarray:
            out = np.full(count, fill)
            out[at] = values
            return out

        state = np.full((count, 5), math.nan)
        state[at] = [r.state for r in robots]
        torque = np.full((count, 2), math.nan)
        torque[at] = [r.torque for r in robots]
        reference = np.full((count, 3), math.nan)
        reference[at] = [r.reference for r in robots]
        distance = column([r.distance for r in robots])
        desired_distance = column([r.desired_distance for r in robots])
        angle = column([r.angle for r in robots])
        desired_angle = column([r.desired_angle for r in robots])
        solves = [r.solve for r in robots]
        strings = [""] * count
        status, policy = list(strings), list(strings)
        for i, s in zip(at.tolist(), solves, strict=True):
            status[i] = str(s.status)
            policy[i] = str(s.policy or "")
        doubles = {
            "x": state[:, 0],
            "y": state[:, 1],
            "psi": state[:, 2],
            "u": state[:, 3],
            "omega": state[:, 4],
            "tau_r": torque[:, 0],
            "tau_l": torque[:, 1],
            "ref_x": reference[:, 0],
            "ref_y": reference[:, 1],
            "ref_psi": reference[:, 2],
            "distance": distance,
            "desired_distance": desired_distance,
            "distance_error": distance - desired_distance,
            "angle_deg": np.degrees(angle),
            "desired_angle_deg": np.degrees(desired_angle),
            "angle_error_deg": np.degrees(wrap(angle - desired_angle)),
            "tracking_error": np.hypot(*(state[:, :2] - reference[:, :2]).T),
            "residual": column([float(s.residual) for s in solves]),
            "solve_time_ms": column([float(s.solve_time) for s in solves]) * 1e3,
            "speed_slack_mps": column([float(s.speed_slack) for s in solves], 0.0),
            "turn_slack_radps": column([float(s.turn_slack) for s in solves], 0.0),
            "robots_slack_m": column([float(s.robots_slack) for s in solves], 0.0),
            "obstacles_slack_m": column([float(s.obstacles_slack) for s in solves], 0.0),
        }
        counts = {
            "converged": column([bool(s.converged) for s in solves], 0),
            "iterations": column([int(s.iterations) for s in solves], 0),
        }
        out = [_key(1, 0) + _varint(int(step.index)), _key(2, 1) + struct.pack("<d", step.time)]
        for name, number, kind in _FIELDS[2:]:
            if kind == "double":
                out.append(_packed(number, np.ascontiguousarray(doubles[name], "<f8").tobytes()))
            elif kind == "count":
                out.append(_packed(number, _varints(counts[name])))
            else:
                out.append(_strings(number, status if name == "status" else policy))
        return b"".join(out), self._scene_of(state, seconds, nanos)

    def _scene_of(self, state: np.ndarray, seconds: int, nanos: int) -> bytes:
        """``/scene``: every robot's heading segment, leaders and followers apart."""
        shown = np.isfinite(state[:, :3]).all(axis=1)
        x, y, psi = state[:, 0], state[:, 1], state[:, 2]
        tip_x = x + BODY_SIZE[0] * np.cos(psi)
        tip_y = y + BODY_SIZE[0] * np.sin(psi)
        for (entity, line), mask in zip(
            self._lines, (self._leaders & shown, ~self._leaders & shown), strict=True
        ):
            entity.timestamp.seconds = seconds
            entity.timestamp.nanos = nanos
            ends = np.stack([x[mask], y[mask], tip_x[mask], tip_y[mask]], axis=1).reshape(-1, 2)
            del line.points[:]
            line.points.extend([Point3(x=a, y=b, z=0.05) for a, b in ends.tolist()])
        return self._scene.SerializeToString()
