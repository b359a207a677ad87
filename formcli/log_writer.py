"""Write one run to one MCAP file, step by step, while the run goes.

Topics (log and publish times are simulation time in integer nanoseconds):

- ``/robots/<name>/state`` ``formcli.RobotStep``, one per robot and step;
- ``/robots/<name>/solver`` ``formcli.SolverStep``, one per robot and step;
- ``/tf`` ``foxglove.FrameTransforms``, one per step: transform ``world`` -> ``<name>`` for
  every robot (translation ``(x, y, 0)``, rotation ``psi`` about z);
- ``/scene`` ``foxglove.SceneUpdate``, one per step, the moving part of the 3D scene;
- ``/scene/trails`` ``foxglove.SceneUpdate``, one message every ``TRAIL_PERIOD`` (0.25 s,
  rounded to whole steps; the first at step 0): entities ``trail/<name>``, line strips in
  ``world`` through each robot's positions at those times (the last ``TRAIL_POINTS``), so a
  trail costs a few bytes per step;
- ``/scene/static`` ``foxglove.SceneUpdate``, one message at log time 0: the robots' bodies
  (frame-locked to their frames) and the root leader's reference path;
- ``/events`` ``foxglove.Log``, solver events, only when they happen (see below).

Entity ids are stable and lifetimes 0 (until replaced), so a viewer updates entities in place;
every message of a topic holds all of that topic's entities, so seeking shows the right state.

``/scene/static`` (once, at log time 0):

``robot/<name>``
    the body (cube ``BODY_SIZE``, orange for the root leader, blue for followers), a black
    heading arrow along the robot's x axis and the robot's name, in frame ``<name>`` with
    ``frame_locked`` true: it moves with the robot's ``/tf`` transform, so it never needs
    sending again.
``path/<root>``
    line strip in ``world`` through the root leader's reference path over the planned run
    (at most ``PATH_POINTS`` points); absent when the scenario text cannot be read.

``/scene`` (every step):

``trail-head/<name>``
    line in ``world`` from the last stored trail point (``/scene/trails``) to the robot.
``reference/<root>``
    sphere in ``world`` at the point of the path the root leader tracks now.
``desired/<name>`` (followers)
    a translucent body and arrow in ``world`` at the follower's desired pose (its formation
    slot about its leader's current pose).
``link/<name>`` (followers)
    line from the follower to its leader, coloured by the follower's formation position error
    ``e = |(x, y) - (ref_x, ref_y)|``: green at 0, yellow at ``LINK_ERROR_SCALE / 2``, red at
    ``LINK_ERROR_SCALE`` (0.05 m) and above.

``/events`` messages (``name`` is the robot): ``WARNING`` when a QP did not converge or a
failure policy (``hold``, ``fallback:NAME``) was used, ``ERROR`` for ``abort``, ``INFO`` when
a wheel torque reaches a torque limit and when it leaves it (within ``LIMIT_TOLERANCE``); none
for a robot ``SKIPPED`` by an abort (only the robot that failed has its events). The
torque limits come from the scenario text of the run info and are stored in the ``formcli.run``
metadata (``torque_limits``); when the text cannot be read there are no limit events.

Metadata records: ``formcli.run`` and ``formcli.versions`` at open, ``formcli.result`` at close;
attachment ``scenario.yaml`` holds the scenario text. See :mod:`formcli.log_schema` for fields.

The file is written to ``.<name>.partial`` beside the target and renamed to the target on
:meth:`RunLogWriter.close`, so a finished log appears atomically; chunks are small (64 KiB) and
flushed as they complete, so a killed run leaves a readable partial file that loses little.

Cost: :class:`StepEncoder` builds every message once and afterwards only sets the fields that
change (fixed geometry, colours and the reference path are never rebuilt), and the MCAP
records of a step are packed in one pass (:class:`_Writer`). On the 2-core development machine
a step of the paper's three robots costs about 0.07 ms to encode and 0.04 ms to write (0.11 ms,
45 ms for the 400-step run; opening and closing the file add about 9 ms); the encoded step is
about 2.8 kB before compression (the static scene, once, 8 kB).
"""

from __future__ import annotations

import io
import itertools
import json
import math
import os
import struct
from dataclasses import asdict
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
import yaml
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

try:  # private to mcap: without it the writer uses mcap's own add_message
    from mcap._chunk_builder import ChunkBuilder
except ImportError:  # pragma: no cover - other mcap versions
    ChunkBuilder = None  # type: ignore[assignment,misc]

from formcli import __version__, log_schema
from formcli.records import RobotStep, RunInfo, RunSummary, StepRecord

CHUNK_SIZE = 64 * 1024
"""Uncompressed chunk size (bytes) after which a chunk is compressed and written."""

WORLD_FRAME = "world"
RUN_METADATA = "formcli.run"
VERSIONS_METADATA = "formcli.versions"
RESULT_METADATA = "formcli.result"
SCENARIO_ATTACHMENT = "scenario.yaml"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
TRAILS_TOPIC = "/scene/trails"
STATIC_SCENE_TOPIC = "/scene/static"
EVENTS_TOPIC = "/events"

SKIPPED = "skipped"
"""Solver status of a robot whose QP was not solved because an ``abort`` of a robot before it
stopped the step (its policy is ""). Such a record has no ``/events`` message and is left out
of the log summary's solver statistics (:func:`formcli.log_reader.summarize`)."""

BODY_SIZE = (0.2, 0.15, 0.1)
"""Body cube size (m): length along heading, width, height."""

TRAIL_PERIOD = 0.25
"""Time between two stored points of a robot's trail (s); rounded to whole steps."""

TRAIL_POINTS = 240
"""Most stored points of one trail (the most recent ones; 60 s at ``TRAIL_PERIOD``)."""

PATH_POINTS = 1000
"""Most points of the static reference path."""

LINK_ERROR_SCALE = 0.05
"""Formation position error (m) at and above which a follower's link is drawn red."""

LIMIT_TOLERANCE = 1e-6
"""A wheel torque within this distance (N·m) of a torque limit counts as at the limit."""

_LEADER_COLOR = (0.95, 0.55, 0.1, 1.0)
_FOLLOWER_COLOR = (0.15, 0.45, 0.9, 1.0)
_ARROW_COLOR = (0.1, 0.1, 0.1, 1.0)
_TEXT_COLOR = (1.0, 1.0, 1.0, 1.0)
_REFERENCE_COLOR = (0.5, 0.5, 0.5, 0.8)
_PATH_COLOR = (0.6, 0.6, 0.6, 0.8)
_GHOST_ALPHA = 0.3
_TRAIL_ALPHA = 0.7
_TRAIL_Z = 0.0
_TRAIL_THICKNESS = 0.015
_LINK_Z = 0.05
_NAN_COLOR = (0.5, 0.5, 0.5, 1.0)
_TWO_PI = 2.0 * math.pi


def state_topic(name: str) -> str:
    """Topic of robot ``name``'s ``formcli.RobotStep`` messages."""
    return f"/robots/{name}/state"


def solver_topic(name: str) -> str:
    """Topic of robot ``name``'s ``formcli.SolverStep`` messages."""
    return f"/robots/{name}/solver"


def partial_path(path: Path) -> Path:
    """Temporary path ``.<name>.partial`` beside ``path`` used while the run is written."""
    return path.with_name(f".{path.name}.partial")


def sim_ns(time: float) -> int:
    """Simulation time (s) to integer nanoseconds, ``round(time * 1e9)``."""
    return int(round(time * 1e9))


def link_color(error: float) -> tuple[float, float, float, float]:
    """RGBA colour of a follower's link for a formation position error (m).

    Green at 0, yellow at ``LINK_ERROR_SCALE / 2``, red at ``LINK_ERROR_SCALE`` and above,
    linear in between; grey when the error is not finite.
    """
    if not math.isfinite(error):
        return _NAN_COLOR
    t = min(abs(error) / LINK_ERROR_SCALE, 1.0)
    if t <= 0.5:
        return (0.1 + 1.8 * t, 0.8, 0.1, 1.0)
    return (1.0, 1.6 * (1.0 - t), 0.1, 1.0)


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _yaw(psi: float) -> Quaternion:
    """Unit quaternion of a rotation by ``psi`` (rad) about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(psi / 2.0), w=math.cos(psi / 2.0))


def _color(rgba: tuple[float, float, float, float], alpha: float | None = None) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3] if alpha is None else alpha)


def _wrap(angle: float) -> float:
    """``angle`` (rad) wrapped to ``(-pi, pi]``, as :func:`formcli.angles.wrap`."""
    return math.pi - (math.pi - angle) % _TWO_PI


def _floats(values: Any) -> list[float]:
    """A vector as a list of Python floats (fast for float ndarrays)."""
    if isinstance(values, np.ndarray) and values.dtype == np.float64:
        return values.tolist()
    return np.asarray(values, dtype=float).tolist()


def _scenario(info: RunInfo) -> Any:
    """The run's scenario model from its text, or None when the text is not a valid scenario."""
    from formcli.scenario import Scenario  # imported here: the scenario module is heavier

    try:
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when available
        data = yaml.load(info.scenario_text, Loader=loader)  # noqa: S506 - a safe loader
        return Scenario.model_validate(data) if isinstance(data, dict) else None
    except Exception:  # any YAML or validation error: the scene simply has less in it
        return None


def torque_limits(scenario: Any) -> tuple[list[float], list[float]] | None:
    """``(min, max)`` wheel torque limits (N·m, right then left) of a scenario model, or None.

    Unbounded sides are ``-inf`` / ``inf``.
    """
    if scenario is None:
        return None
    lo, hi = scenario.mpc.torque_limits.arrays(2, "torque_limits")
    return [float(v) for v in lo], [float(v) for v in hi]


def _limits_json(limits: tuple[list[float], list[float]] | None) -> str:
    if limits is None:
        return "null"

    def side(values: list[float]) -> list[float | None]:
        return [v if math.isfinite(v) else None for v in values]

    return json.dumps({"min": side(limits[0]), "max": side(limits[1])})


def run_metadata(info: RunInfo, limits: tuple[list[float], list[float]] | None) -> dict[str, str]:
    """String values of the ``formcli.run`` metadata record.

    ``torque_limits`` is JSON ``{"min": [right, left], "max": [right, left]}`` (N·m, ``null``
    for an unbounded side) or ``null`` when unknown; ``scene`` holds the scene constants.
    """
    robots = [asdict(r) for r in info.robots]
    scene = {
        "trail_period_s": TRAIL_PERIOD,
        "trail_points": TRAIL_POINTS,
        "link_error_scale_m": LINK_ERROR_SCALE,
        "limit_tolerance_nm": LIMIT_TOLERANCE,
    }
    return {
        "scenario_name": str(info.scenario_name),
        "scenario_path": str(info.scenario_path),
        "solver": str(info.solver),
        "solver_options": json.dumps(info.solver_options, sort_keys=True, default=str),
        "dt": repr(float(info.dt)),
        "planned_steps": str(int(info.steps)),
        "robots": json.dumps(robots),
        "torque_limits": _limits_json(limits),
        "scene": json.dumps(scene, sort_keys=True),
        "formation_tolerance": json.dumps(asdict(info.tolerance), sort_keys=True),
    }


class _RobotScene:
    """Handles on one robot's parts of the persistent messages, updated in place each step.

    Sub-message handles are kept because fetching one from its parent costs more than setting
    a field (upb); a handle stays valid while its parent lives.
    """

    def __init__(self, name: str, leader: str | None) -> None:
        self.name = name
        self.leader = leader
        self.state_topic = state_topic(name)
        self.solver_topic = solver_topic(name)
        self.state = log_schema.RobotStep()
        self.solver = log_schema.SolverStep()
        self.stamps: list[Any] = []  # Timestamp handles of the transform and the entities
        self.translation: Any = None
        self.rotation: Any = None
        self.trail: Any = None  # repeated Point3 of the stored trail (on TRAILS_TOPIC)
        self.trail_stamp: Any = None
        self.head: tuple[Any, Any] | None = None  # last stored point and current position
        self.reference: Any = None  # root leader: position of the reference sphere
        self.desired: tuple[Any, Any, Any, Any] | None = None  # follower: ghost poses
        self.link: tuple[Any, Any, Any] | None = None  # follower: link ends and colour
        self.limit_state: list[str | None] = [None, None]  # per wheel: None, "min" or "max"
        self.position = (math.nan, math.nan)


class StepEncoder:
    """Encode a run's steps into the messages of its log: topic, schema and serialized bytes.

    One encoder serves one run (it keeps the trails and the torque-limit state between steps):
    :class:`RunLogWriter` writes its output to MCAP and :class:`formcli.live.LiveServer` sends
    the same bytes over the Foxglove WebSocket protocol.

    Parameters
    ----------
    info : RunInfo
        The run; its scenario text gives the reference path and the torque limits.
    """

    def __init__(self, info: RunInfo) -> None:
        self.info = info
        scenario = _scenario(info)
        self.torque_limits = torque_limits(scenario)
        self._limit_bounds: tuple[float, float, float, float] | None = None
        if self.torque_limits is not None:
            lo, hi = self.torque_limits
            tol = LIMIT_TOLERANCE
            self._limit_bounds = (lo[0] + tol, lo[1] + tol, hi[0] - tol, hi[1] - tol)
        self._trail_every = max(1, int(round(TRAIL_PERIOD / float(info.dt))))
        self._robots: dict[str, _RobotScene] = {}
        self._tf = FrameTransforms()
        self._scene = SceneUpdate()
        self._trails = SceneUpdate()
        self._static_scene = SceneUpdate()
        for robot in info.robots:
            self._robots[robot.name] = self._build_robot(robot.name, robot.leader)
        self._root = next((r.name for r in info.robots if r.leader is None), None)
        self._static = self._build_static(scenario)

    # -- construction (once per run) ------------------------------------------------------

    def _build_robot(self, name: str, leader: str | None) -> _RobotScene:
        r = _RobotScene(name, leader)
        transform = self._tf.transforms.add(
            parent_frame_id=WORLD_FRAME,
            child_frame_id=name,
            translation=Vector3(),
            rotation=_yaw(0.0),
            timestamp=_timestamp(0),
        )
        r.translation, r.rotation = transform.translation, transform.rotation
        r.stamps.append(transform.timestamp)
        rgba = _LEADER_COLOR if leader is None else _FOLLOWER_COLOR
        length, width, height = BODY_SIZE
        body = self._static_scene.entities.add(
            id=f"robot/{name}", frame_id=name, frame_locked=True, timestamp=_timestamp(0)
        )
        body.cubes.append(
            CubePrimitive(
                pose=Pose(position=Vector3(x=0.0, y=0.0, z=height / 2), orientation=_yaw(0.0)),
                size=Vector3(x=length, y=width, z=height),
                color=_color(rgba),
            )
        )
        body.arrows.append(self._arrow(height, _ARROW_COLOR))
        body.texts.append(
            TextPrimitive(
                pose=Pose(position=Vector3(x=0.0, y=0.0, z=2.5 * height), orientation=_yaw(0.0)),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=_color(_TEXT_COLOR),
                text=name,
            )
        )
        trail = self._trails.entities.add(
            id=f"trail/{name}", frame_id=WORLD_FRAME, timestamp=_timestamp(0)
        )
        r.trail_stamp = trail.timestamp
        r.trail = trail.lines.add(
            type=LinePrimitive.LINE_STRIP,
            pose=Pose(position=Vector3(), orientation=_yaw(0.0)),
            thickness=_TRAIL_THICKNESS,
            color=_color(rgba, _TRAIL_ALPHA),
        ).points
        head = self._entity(r, f"trail-head/{name}")
        line = head.lines.add(
            type=LinePrimitive.LINE_STRIP,
            pose=Pose(position=Vector3(), orientation=_yaw(0.0)),
            thickness=_TRAIL_THICKNESS,
            points=[Point3(z=_TRAIL_Z), Point3(z=_TRAIL_Z)],
            color=_color(rgba, _TRAIL_ALPHA),
        )
        r.head = (line.points[0], line.points[1])
        if leader is None:
            ref = self._entity(r, f"reference/{name}")
            sphere = ref.spheres.add(
                pose=Pose(position=Vector3(z=0.03), orientation=_yaw(0.0)),
                size=Vector3(x=0.06, y=0.06, z=0.06),
                color=_color(_REFERENCE_COLOR),
            )
            r.reference = sphere.pose.position
        else:
            ghost = self._entity(r, f"desired/{name}")
            cube = ghost.cubes.add(
                pose=Pose(position=Vector3(z=height / 2), orientation=_yaw(0.0)),
                size=Vector3(x=length, y=width, z=height),
                color=_color(rgba, _GHOST_ALPHA),
            )
            arrow = ghost.arrows.add()
            arrow.CopyFrom(self._arrow(height, _ARROW_COLOR, _GHOST_ALPHA))
            r.desired = (
                cube.pose.position,
                cube.pose.orientation,
                arrow.pose.position,
                arrow.pose.orientation,
            )
            link = self._entity(r, f"link/{name}")
            line = link.lines.add(
                type=LinePrimitive.LINE_STRIP,
                pose=Pose(position=Vector3(), orientation=_yaw(0.0)),
                thickness=0.02,
                points=[Point3(z=_LINK_Z), Point3(z=_LINK_Z)],
                color=_color(_NAN_COLOR),
            )
            r.link = (line.points[0], line.points[1], line.color)
        return r

    def _entity(
        self,
        r: _RobotScene,
        entity_id: str,
        frame_id: str = WORLD_FRAME,
        frame_locked: bool = False,
    ) -> SceneEntity:
        entity = self._scene.entities.add(
            id=entity_id, frame_id=frame_id, frame_locked=frame_locked, timestamp=_timestamp(0)
        )
        r.stamps.append(entity.timestamp)
        return entity

    @staticmethod
    def _arrow(height: float, rgba: tuple, alpha: float | None = None) -> ArrowPrimitive:
        return ArrowPrimitive(
            pose=Pose(position=Vector3(x=0.0, y=0.0, z=height), orientation=_yaw(0.0)),
            shaft_length=0.25,
            shaft_diameter=0.02,
            head_length=0.08,
            head_diameter=0.05,
            color=_color(rgba, alpha),
        )

    def _build_static(self, scenario: Any) -> bytes:
        msg = self._static_scene  # holds the robots' bodies already
        if scenario is not None and self._root is not None:
            end = float(self.info.steps) * float(self.info.dt)
            n = min(int(self.info.steps) + 1, PATH_POINTS)
            times = np.linspace(0.0, end, max(n, 2))
            poses = scenario.leader_reference.poses(times)
            msg.entities.append(
                SceneEntity(
                    timestamp=_timestamp(0),
                    frame_id=WORLD_FRAME,
                    id=f"path/{self._root}",
                    lines=[
                        LinePrimitive(
                            type=LinePrimitive.LINE_STRIP,
                            pose=Pose(position=Vector3(), orientation=_yaw(0.0)),
                            thickness=0.01,
                            points=[Point3(x=float(p[0]), y=float(p[1]), z=0.0) for p in poses],
                            color=_color(_PATH_COLOR),
                        )
                    ],
                )
            )
        return msg.SerializeToString()

    # -- public API -----------------------------------------------------------------------

    def channels(self) -> list[tuple[str, Any]]:
        """``(topic, message class)`` of every channel, in registration order."""
        out: list[tuple[str, Any]] = []
        for r in self._robots.values():
            out.append((r.state_topic, log_schema.RobotStep))
            out.append((r.solver_topic, log_schema.SolverStep))
        out += [
            (TF_TOPIC, FrameTransforms),
            (SCENE_TOPIC, SceneUpdate),
            (TRAILS_TOPIC, SceneUpdate),
            (STATIC_SCENE_TOPIC, SceneUpdate),
            (EVENTS_TOPIC, Log),
        ]
        return out

    def static_messages(self) -> list[tuple[str, bytes]]:
        """Messages logged once at log time 0: ``[(STATIC_SCENE_TOPIC, bytes)]``."""
        return [(STATIC_SCENE_TOPIC, self._static)]

    def encode(self, step: StepRecord) -> list[tuple[str, bytes]]:
        """Encode one control step; call it for every step, in order.

        Parameters
        ----------
        step : StepRecord
            Every robot at this step; robots must be in the run info.

        Returns
        -------
        list of (str, bytes)
            Topic and serialized message: state and solver messages in the step's robot
            order, then ``/tf``, ``/scene``, ``/scene/trails`` (every ``TRAIL_PERIOD``) and
            any ``/events``.

        Raises
        ------
        KeyError
            A robot of the step is not in the run info.
        """
        ns = sim_ns(step.time)
        seconds, nanos = divmod(ns, 1_000_000_000)
        index = int(step.index)
        out: list[tuple[str, bytes]] = []
        events: list[Log] = []
        seen: list[tuple[_RobotScene, float, float, float, float, float]] = []
        limits = self._limit_bounds
        if limits is not None:
            lo_r, lo_l, hi_r, hi_l = limits
        for robot in step.robots:
            r = self._robots.get(robot.name)
            if r is None:
                raise KeyError(f"robot {robot.name!r} is not in the run info")
            try:
                x, y, psi, u, omega = robot.state.tolist()
                tau_r, tau_l = robot.torque.tolist()
                ref_x, ref_y, ref_psi = robot.reference.tolist()
            except AttributeError:  # not ndarrays
                x, y, psi, u, omega = _floats(robot.state)
                tau_r, tau_l = _floats(robot.torque)
                ref_x, ref_y, ref_psi = _floats(robot.reference)
            distance = float(robot.distance)
            desired_distance = float(robot.desired_distance)
            angle = float(robot.angle)
            desired_angle = float(robot.desired_angle)
            error = math.hypot(x - ref_x, y - ref_y)
            m = r.state
            m.step = index
            m.time = float(step.time)
            m.x = x
            m.y = y
            m.psi = psi
            m.u = u
            m.omega = omega
            m.tau_r = tau_r
            m.tau_l = tau_l
            m.ref_x = ref_x
            m.ref_y = ref_y
            m.ref_psi = ref_psi
            m.distance = distance
            m.desired_distance = desired_distance
            m.distance_error = distance - desired_distance
            m.angle_deg = math.degrees(angle)
            m.desired_angle_deg = math.degrees(desired_angle)
            m.angle_error_deg = math.degrees(_wrap(angle - desired_angle))
            m.tracking_error = error
            out.append((r.state_topic, m.SerializeToString()))
            s = robot.solve
            sm = r.solver
            sm.step = index
            sm.status = str(s.status)
            sm.converged = bool(s.converged)
            sm.iterations = int(s.iterations)
            sm.residual = float(s.residual)
            sm.solve_time_ms = float(s.solve_time) * 1e3
            policy = str(getattr(s, "policy", "") or "")
            sm.policy = policy
            out.append((r.solver_topic, sm.SerializeToString()))
            r.position = (x, y)
            seen.append((r, psi, ref_x, ref_y, ref_psi, error))
            if s.status == SKIPPED:  # no solver ran: only the robot that failed has events
                continue
            if limits is None:
                if not s.converged or policy:
                    self._robot_events(events, r, robot, index, step.time, tau_r, tau_l, None)
            else:
                states = [
                    "max" if tau_r >= hi_r else ("min" if tau_r <= lo_r else None),
                    "max" if tau_l >= hi_l else ("min" if tau_l <= lo_l else None),
                ]
                if not s.converged or policy or states != r.limit_state:
                    self._robot_events(events, r, robot, index, step.time, tau_r, tau_l, states)
        stored = False
        for r, psi, ref_x, ref_y, ref_psi, error in seen:
            x, y = r.position
            for stamp in r.stamps:
                stamp.seconds = seconds
                stamp.nanos = nanos
            r.translation.x = x
            r.translation.y = y
            r.rotation.z = math.sin(psi / 2.0)
            r.rotation.w = math.cos(psi / 2.0)
            stored = self._update_trail(r, index, x, y, seconds, nanos) or stored
            if r.reference is not None:
                r.reference.x = ref_x
                r.reference.y = ref_y
            if r.desired is not None:
                qz, qw = math.sin(ref_psi / 2.0), math.cos(ref_psi / 2.0)
                for position, orientation in (r.desired[:2], r.desired[2:]):
                    position.x = ref_x
                    position.y = ref_y
                    orientation.z = qz
                    orientation.w = qw
            if r.link is not None:
                leader = self._robots.get(r.leader) if r.leader is not None else None
                lx, ly = leader.position if leader is not None else (math.nan, math.nan)
                a, b, color = r.link
                a.x = x
                a.y = y
                b.x = lx
                b.y = ly
                color.r, color.g, color.b, color.a = link_color(error)
        out.append((TF_TOPIC, self._tf.SerializeToString()))
        out.append((SCENE_TOPIC, self._scene.SerializeToString()))
        if stored:
            out.append((TRAILS_TOPIC, self._trails.SerializeToString()))
        for event in events:
            event.timestamp.seconds = seconds
            event.timestamp.nanos = nanos
            out.append((EVENTS_TOPIC, event.SerializeToString()))
        return out

    # -- per-step helpers -----------------------------------------------------------------

    def _update_trail(
        self, r: _RobotScene, index: int, x: float, y: float, seconds: int, nanos: int
    ) -> bool:
        """Store (x, y) in the trail every ``TRAIL_PERIOD``; True when it did.

        The head segment (on ``/scene``) runs from the last stored point to (x, y).
        """
        assert r.head is not None
        start, end = r.head
        end.x = x
        end.y = y
        if index % self._trail_every != 0 and len(r.trail):
            return False
        r.trail.add(x=x, y=y, z=_TRAIL_Z)
        if len(r.trail) > TRAIL_POINTS:
            del r.trail[0]
        r.trail_stamp.seconds = seconds
        r.trail_stamp.nanos = nanos
        start.x = x
        start.y = y
        return True

    def _robot_events(
        self,
        events: list[Log],
        r: _RobotScene,
        robot: RobotStep,
        index: int,
        time: float,
        tau_r: float,
        tau_l: float,
        states: list[str | None] | None,
    ) -> None:
        """Append the ``/events`` messages of one robot at one step.

        ``states`` are the wheels' limit states now (None, "min", "max"), None without limits.
        """
        s = robot.solve
        policy = str(getattr(s, "policy", "") or "")
        where = f"step {index} (t = {time:.3f} s)"
        if not s.converged:
            events.append(
                Log(
                    level=Log.WARNING,
                    name=r.name,
                    message=f"{r.name}: QP not converged at {where}: status {s.status}, "
                    f"{int(s.iterations)} iterations, residual {float(s.residual):.3g}",
                )
            )
        if policy:
            if policy == "abort":
                level, what = Log.ERROR, "the run is aborted"
            elif policy == "hold":
                level, what = Log.WARNING, "the previous torques are held"
            elif policy.startswith("fallback:"):
                level = Log.WARNING
                what = f"the QP is solved by the fallback solver {policy.split(':', 1)[1]}"
            else:
                level, what = Log.WARNING, "see the solver topic"
            message = f"{r.name}: failure policy {policy!r} at {where}: {what}"
            events.append(Log(level=level, name=r.name, message=message))
        if self.torque_limits is None or states is None:
            return
        lo, hi = self.torque_limits
        for wheel, (label, tau) in enumerate((("right", tau_r), ("left", tau_l))):
            state, previous = states[wheel], r.limit_state[wheel]
            if state == previous:
                continue
            if state is not None:
                bound = hi[wheel] if state == "max" else lo[wheel]
                text = f"{label} torque at its {state} limit {bound:g} N·m"
            else:
                text = f"{label} torque off its {previous} limit ({tau:.4f} N·m)"
            events.append(Log(level=Log.INFO, name=r.name, message=f"{r.name}: {where}: {text}"))
        r.limit_state = states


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


class _MessageIndex(MessageIndex):
    """``MessageIndex`` that packs its entries with one ``struct`` call (same bytes)."""

    def write(self, stream: Any) -> None:
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(n * 16)
        stream.write(struct.pack(f"<{2 * n}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


class _Writer(Writer):
    """``mcap.writer.Writer`` with a cheap way to add the messages of one step.

    The library's ``add_message`` builds a record object and packs it field by field, and its
    message indexes pack one number at a time (together about 8 us a message);
    :meth:`add_messages` packs each record with one ``struct`` call and keeps the same
    statistics, chunk times and message indexes, so the file is byte for byte the same
    (``tests/test_log_writer.py`` checks it). It reaches into the writer's private state, so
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


class RunLogWriter:
    """Write one run to one MCAP file.

    Parameters
    ----------
    path : Path
        Target file. While running, data goes to ``.<name>.partial`` in the same directory;
        :meth:`close` renames it to ``path``. The parent directory is created if missing.
    info : RunInfo
        What is known before the first step; written as metadata and attachment at once.
    force : bool
        Overwrite ``path`` if it exists. Without it an existing ``path`` raises
        ``FileExistsError`` before anything is written.
    fast : bool
        Use the cheaper message writer (the default; same bytes as mcap's own, which
        ``fast=False`` uses).

    Notes
    -----
    Used as a context manager, an exception inside the ``with`` block closes the log with
    status ``"aborted"`` (``"interrupted"`` for ``KeyboardInterrupt``) and still publishes it;
    leaving the block normally without :meth:`close` closes it as ``"completed"``. The step
    count is then the number of steps written.
    """

    def __init__(self, path: Path, info: RunInfo, force: bool = False, fast: bool = True) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise IsADirectoryError(f"log path {self.path} is a directory")
        if self.path.exists() and not force:
            raise FileExistsError(f"log file {self.path} exists (use --force to overwrite)")
        self.partial_path = partial_path(self.path)
        self.info = info
        self.steps_written = 0
        self._closed = False
        self._event_sequence = 0
        self._encoder = StepEncoder(info)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.partial_path, "wb")
        try:
            self._writer = _Writer(
                self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD
            )
            self._writer.start(profile="", library=f"{LIBRARY_IDENTIFIER} formcli/{__version__}")
            self._writer._fast &= fast
            self._writer.add_metadata(RUN_METADATA, run_metadata(info, self._encoder.torque_limits))
            self._writer.add_metadata(
                VERSIONS_METADATA, {str(k): str(v) for k, v in info.versions.items()}
            )
            self._writer.add_attachment(
                create_time=0,
                log_time=0,
                name=SCENARIO_ATTACHMENT,
                media_type="application/yaml",
                data=info.scenario_text.encode("utf-8"),
            )
            self._channels = self._register_channels()
            static = [(self._channels[t], 0, data) for t, data in self._encoder.static_messages()]
            self._writer.add_messages(static, 0)
            self._file.flush()
        except BaseException:
            self._file.close()
            self.partial_path.unlink(missing_ok=True)
            raise

    def _register_channels(self) -> dict[str, int]:
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, message_class in self._encoder.channels():
            name = message_class.DESCRIPTOR.full_name
            if name not in schema_ids:
                schema_ids[name] = self._writer.register_schema(
                    name=name, encoding=SchemaEncoding.Protobuf, data=schema_data(message_class)
                )
            channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema_ids[name]
            )
        return channels

    def write_step(self, step: StepRecord) -> None:
        """Append every robot's records of one control step.

        Parameters
        ----------
        step : StepRecord
            Log time of all its messages is ``round(step.time * 1e9)`` ns (simulation time).

        Raises
        ------
        KeyError
            A robot of the step is not in the run info (nothing of the step is written).
        """
        if self._closed:
            raise RuntimeError(f"run log {self.path} is closed")
        ns = sim_ns(step.time)
        seq = int(step.index)
        channels = self._channels
        messages = []
        for topic, data in self._encoder.encode(step):
            if topic == EVENTS_TOPIC:
                self._event_sequence += 1
                messages.append((channels[topic], self._event_sequence, data))
            else:
                messages.append((channels[topic], seq, data))
        self._writer.add_messages(messages, ns)
        self.steps_written += 1
        # Completed chunks go to the OS at once, so a killed run loses at most one chunk.
        self._file.flush()

    def close(self, summary: RunSummary) -> Path:
        """Write the ``formcli.result`` record and the index, then publish the file.

        Parameters
        ----------
        summary : RunSummary
            How the run ended.

        Returns
        -------
        Path
            The published log file.
        """
        if self._closed:
            raise RuntimeError(f"run log {self.path} is already closed")
        self._closed = True
        try:
            result = {
                "status": str(summary.status),
                "steps": str(int(summary.steps)),
                "message": str(summary.message),
            }
            if summary.extra:
                result["extra"] = json.dumps(summary.extra, sort_keys=True, default=str)
            self._writer.add_metadata(RESULT_METADATA, result)
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()
        os.replace(self.partial_path, self.path)
        return self.path

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._closed

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._closed:
            return
        if exc is None:
            status, message = "completed", ""
        elif isinstance(exc, KeyboardInterrupt):
            status, message = "interrupted", "interrupted by the user"
        else:
            status, message = "aborted", f"{type(exc).__name__}: {exc}"
        self.close(RunSummary(status=status, steps=self.steps_written, message=message))


__all__ = [
    "CHUNK_SIZE",
    "EVENTS_TOPIC",
    "SCENE_TOPIC",
    "SKIPPED",
    "STATIC_SCENE_TOPIC",
    "TF_TOPIC",
    "TRAILS_TOPIC",
    "RunLogWriter",
    "StepEncoder",
    "link_color",
    "run_metadata",
    "schema_data",
    "partial_path",
    "sim_ns",
    "solver_topic",
    "state_topic",
]
