"""Encoder of ``/tf``: one ``foxglove.FrameTransforms`` a step, ``world`` -> ``<name>``.

Each robot's transform has translation ``(x, y, 0)`` and rotation ``psi`` about z.
"""

from __future__ import annotations

import math
from typing import Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

from formcli.log.encoders.primitives import timestamp, yaw
from formcli.log.topics import WORLD_FRAME


class TransformEncoder:
    """The ``/tf`` message of a run, updated in place every step.

    Parameters
    ----------
    names : list of str
        The robots, in the run info's order (the order of the transforms).
    """

    def __init__(self, names: list[str]) -> None:
        self.message = FrameTransforms()
        self._handles: dict[str, tuple[Any, Any, Any]] = {}
        for name in names:
            t = self.message.transforms.add(
                parent_frame_id=WORLD_FRAME,
                child_frame_id=name,
                translation=Vector3(),
                rotation=yaw(0.0),
                timestamp=timestamp(0),
            )
            # Sub-message handles: fetching one from its parent costs more than setting a field.
            self._handles[name] = (t.translation, t.rotation, t.timestamp)

    def handle(self, name: str) -> tuple[Any, Any, Any]:
        """What :meth:`update` takes for robot ``name`` (its transform's parts)."""
        return self._handles[name]

    def update(self, poses: list[tuple], seconds: int, nanos: int) -> None:
        """Set the transforms of one step.

        Parameters
        ----------
        poses : list of tuple
            Per robot of the step ``(handle, _, x, y, psi, ...)``: its :meth:`handle` and
            pose (m, rad); further items are ignored.
        seconds, nanos : int
            Log time of the step.
        """
        for (translation, rotation, stamp), _, x, y, psi, *_ in poses:
            stamp.seconds = seconds
            stamp.nanos = nanos
            translation.x = x
            translation.y = y
            rotation.z = math.sin(psi / 2.0)
            rotation.w = math.cos(psi / 2.0)

    def serialize(self) -> bytes:
        """The message as it stands."""
        return self.message.SerializeToString()
