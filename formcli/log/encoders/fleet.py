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

import numpy as np
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

from formcli.log import schema as log_schema
from formcli.log.encoders.primitives import color, yaw
from formcli.log.encoders.scene import _FOLLOWER_COLOR, _LEADER_COLOR, BODY_SIZE
from formcli.log.topics import WORLD_FRAME
from formcli.records import RunInfo, StepRecord, wrap

FLEET_TOPIC = "/fleet"
"""The fleet layout's topic of ``formcli.FleetStep``."""

SEGMENT_THICKNESS = 0.06
"""Width of a robot's heading segment on ``/scene`` (m)."""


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
        message = log_schema.FleetStep(
            step=int(step.index),
            time=float(step.time),
            x=state[:, 0].tolist(),
            y=state[:, 1].tolist(),
            psi=state[:, 2].tolist(),
            u=state[:, 3].tolist(),
            omega=state[:, 4].tolist(),
            tau_r=torque[:, 0].tolist(),
            tau_l=torque[:, 1].tolist(),
            ref_x=reference[:, 0].tolist(),
            ref_y=reference[:, 1].tolist(),
            ref_psi=reference[:, 2].tolist(),
            distance=distance.tolist(),
            desired_distance=desired_distance.tolist(),
            distance_error=(distance - desired_distance).tolist(),
            angle_deg=np.degrees(angle).tolist(),
            desired_angle_deg=np.degrees(desired_angle).tolist(),
            angle_error_deg=np.degrees(wrap(angle - desired_angle)).tolist(),
            tracking_error=np.hypot(*(state[:, :2] - reference[:, :2]).T).tolist(),
            status=status,
            converged=column([bool(s.converged) for s in solves], 0).astype(bool).tolist(),
            iterations=column([int(s.iterations) for s in solves], 0).astype(np.int64).tolist(),
            residual=column([float(s.residual) for s in solves]).tolist(),
            solve_time_ms=(column([float(s.solve_time) for s in solves]) * 1e3).tolist(),
            policy=policy,
            speed_slack_mps=column([float(s.speed_slack) for s in solves], 0.0).tolist(),
            turn_slack_radps=column([float(s.turn_slack) for s in solves], 0.0).tolist(),
            robots_slack_m=column([float(s.robots_slack) for s in solves], 0.0).tolist(),
            obstacles_slack_m=column([float(s.obstacles_slack) for s in solves], 0.0).tolist(),
        )
        return message.SerializeToString(), self._scene_of(state, seconds, nanos)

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
