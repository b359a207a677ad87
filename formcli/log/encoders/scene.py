"""Encoder of the 3D scene: ``/scene/static``, ``/scene`` and ``/scene/trails``.

Entity ids are stable and lifetimes 0 (until replaced), so a viewer updates entities in place;
every message of a topic holds all of that topic's entities, so seeking shows the right state.

``/scene/static`` (once, at log time 0):

``robot/<name>``
    the body (cube ``BODY_SIZE``, orange for the root leader, blue for followers), a black
    heading arrow along the robot's x axis and the robot's name, in frame ``<name>`` with
    ``frame_locked`` true: it moves with the robot's ``/tf`` transform, so it never needs
    sending again; under it a translucent disc of the robot's ``radius``, the body the
    safety verdict judges (:mod:`formcli.safety`).
``obstacle/<i>``
    obstacle ``i`` of the scenario's ``obstacles`` list in ``world`` (dark red, 0.3 m high):
    a cylinder for a circle, a box with rounded ends for a wall, a top face and outline for a
    polygon; a moving circle is on ``/scene`` instead, at its centre of each step.
``path/<root>``
    line strip in ``world`` through the root leader's reference path over the planned run
    (at most ``PATH_POINTS`` points); absent when the scenario text cannot be read.

``/scene`` (every step):

``trail-head/<name>``
    line in ``world`` from the last stored trail point (``/scene/trails``) to the robot.
``obstacle/<i>`` (moving circles)
    the cylinder at ``center + velocity * t``.
``reference/<root>``
    sphere in ``world`` at the point of the path the root leader tracks now.
``desired/<name>`` (followers)
    a translucent body and arrow in ``world`` at the follower's desired pose (its formation
    slot about its leader's current pose).
``link/<name>`` (followers)
    line from the follower to its leader, coloured by the follower's formation position error
    ``e = |(x, y) - (ref_x, ref_y)|``: green at 0, yellow at ``LINK_ERROR_SCALE / 2``, red at
    ``LINK_ERROR_SCALE`` (0.05 m) and above.

A formation that changes (``formation.schedule`` or ``assign: optimal``, issue 21) is drawn
phase by phase: at every step that takes a formation (``StepRecord.slots``) each link moves
to the robot the follower now follows, and its ``desired/<name>`` ghost gains a label,
``<slot> -> <leader>``: the slot it took (as the scenario names it) and whom it follows. A
run whose formation never changes has no label (its scene is as before).

``/scene/trails`` (one message every ``TRAIL_PERIOD``, 0.25 s rounded to whole steps; the
first at step 0): entities ``trail/<name>``, line strips in ``world`` through each robot's
positions at those times (the last ``TRAIL_POINTS``), so a trail costs a few bytes per step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

from formcli.log.encoders.primitives import (
    color,
    length_delimited,
    string_field,
    timestamp,
    yaw,
)
from formcli.log.topics import WORLD_FRAME
from formcli.records import Obstacle, RunInfo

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
_LABEL_Z = 0.6  # m: a slot label above the robot's name (at 2.5 body heights)
_NAN_COLOR = (0.5, 0.5, 0.5, 1.0)
_BODY_ALPHA = 0.25  # the body disc at the robot's radius, under the cube
_BODY_DISC_HEIGHT = 0.02
_OBSTACLE_COLOR = (0.55, 0.2, 0.2, 0.85)
_OBSTACLE_HEIGHT = 0.3
_SCENE_ENTITIES = SceneUpdate.DESCRIPTOR.fields_by_name["entities"].number
_ENTITY_FRAME = SceneEntity.DESCRIPTOR.fields_by_name["frame_id"].number
_ENTITY_ID = SceneEntity.DESCRIPTOR.fields_by_name["id"].number
_ENTITY_TEXTS = SceneEntity.DESCRIPTOR.fields_by_name["texts"].number
_TEXT_TEXT = TextPrimitive.DESCRIPTOR.fields_by_name["text"].number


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


def _arrow(height: float, rgba: tuple, alpha: float | None = None) -> ArrowPrimitive:
    return ArrowPrimitive(
        pose=Pose(position=Vector3(x=0.0, y=0.0, z=height), orientation=yaw(0.0)),
        shaft_length=0.25,
        shaft_diameter=0.02,
        head_length=0.08,
        head_diameter=0.05,
        color=color(rgba, alpha),
    )


class _RobotScene:
    """Handles on one robot's parts of the persistent scene messages, updated in place.

    Sub-message handles are kept because fetching one from its parent costs more than setting
    a field (upb); a handle stays valid while its parent lives.
    """

    def __init__(self, name: str, leader: str | None) -> None:
        self.name = name
        self.leader = leader
        self.stamps: list[Any] = []  # Timestamp handles of the entities on /scene
        self.trail: Any = None  # repeated Point3 of the stored trail (on TRAILS_TOPIC)
        self.trail_stamp: Any = None
        self.head: tuple[Any, Any] | None = None  # last stored point and current position
        self.leader_scene: _RobotScene | None = None  # the leader's, for the link
        self.reference: Any = None  # root leader: position of the reference sphere
        self.desired: tuple[Any, Any, Any, Any] | None = None  # follower: ghost poses
        self.link: tuple[Any, Any, Any] | None = None  # follower: link ends and colour
        self.ghost: SceneEntity | None = None  # follower: the desired pose's entity
        self.label: Any = None  # its slot label (a text primitive), once a formation is taken
        self.position = (math.nan, math.nan)


class SceneEncoder:
    """The three scene topics of one run; keeps the trails between steps.

    Parameters
    ----------
    info : RunInfo
        The run (robots, ``dt`` and planned steps).
    scenario : Scenario or None
        The run's scenario model, for the reference path; None leaves the path out.
    epoch_ns : int
        The log's epoch (ns): the time stamp of the messages at scenario time 0.
    bodies : bool
        Draw the robots (False: the static scene holds the obstacles and the path only, for
        the fleet layout, :mod:`formcli.log.encoders.fleet`).
    """

    def __init__(
        self, info: RunInfo, scenario: Any, epoch_ns: int = 0, bodies: bool = True
    ) -> None:
        self.info = info
        self._epoch = int(epoch_ns)
        self._trail_every = max(1, int(round(TRAIL_PERIOD / float(info.dt))))
        self._scene = SceneUpdate()
        self._trails = SceneUpdate()
        self._static_scene = SceneUpdate()
        self._robots: dict[str, _RobotScene] = {}
        self._stamps_extra: list[Any] = []  # timestamps of the moving obstacles on /scene
        self._templates: dict[tuple, SceneEntity] = {}  # robot parts by kind (_template)
        self._body_parts: dict[tuple, tuple[bytes, bytes, bytes]] = {}  # (_body)
        self._bodies: list[bytes] = []  # the robots' entities on /scene/static, serialized
        for robot in info.robots if bodies else ():
            self._robots[robot.name] = self._build_robot(robot.name, robot.leader, robot.radius)
        for r in self._robots.values():
            r.leader_scene = self._robots.get(r.leader) if r.leader is not None else None
        self._roots = [r.name for r in info.robots if r.leader is None]
        self._moving: list[tuple[Obstacle, Any]] = []  # moving circles, their centres
        for i, obstacle in enumerate(info.obstacles):
            self._add_obstacle(i, obstacle)
        self.static = self._build_static(scenario)

    # -- construction (once per run) ------------------------------------------------------

    def _build_robot(self, name: str, leader: str | None, radius: float) -> _RobotScene:
        """Robot ``name``'s entities, each copied from its kind's template (built once per
        colour and radius: :meth:`_template`) with the robot's names set, and the handles
        :meth:`encode` updates."""
        r = _RobotScene(name, leader)
        rgba = _LEADER_COLOR if leader is None else _FOLLOWER_COLOR
        self._bodies.append(self._body(rgba, radius, name))
        trail = self._copy(self._trails, ("trail", rgba), f"trail/{name}")
        r.trail_stamp = trail.timestamp
        r.trail = trail.lines[0].points
        head = self._copy(self._scene, ("head", rgba), f"trail-head/{name}", r)
        r.head = (head.lines[0].points[0], head.lines[0].points[1])
        if leader is None:
            ref = self._copy(self._scene, ("reference",), f"reference/{name}", r)
            r.reference = ref.spheres[0].pose.position
        else:
            ghost = r.ghost = self._copy(self._scene, ("ghost", rgba), f"desired/{name}", r)
            cube, arrow = ghost.cubes[0], ghost.arrows[0]
            r.desired = (
                cube.pose.position,
                cube.pose.orientation,
                arrow.pose.position,
                arrow.pose.orientation,
            )
            link = self._copy(self._scene, ("link",), f"link/{name}", r)
            line = link.lines[0]
            r.link = (line.points[0], line.points[1], line.color)
        return r

    def _body(self, rgba: tuple, radius: float, name: str) -> bytes:
        """Robot ``name``'s body entity on ``/scene/static``, serialized: the bytes protobuf
        writes for its template with the robot's names set (fields go out in field order:
        time stamp, frame, id, ..., the text last, and the text's own text last in it), from
        the template's serialized parts (the static scene is never updated)."""
        parts = self._body_parts.get((rgba, radius))
        if parts is None:
            template = SceneEntity()
            template.CopyFrom(self._template(("body", rgba, radius)))
            text = template.texts[0].SerializeToString()
            del template.texts[:]
            stamp = SceneEntity(timestamp=template.timestamp).SerializeToString()
            rest = template.SerializeToString()
            assert rest.startswith(stamp)
            parts = self._body_parts[(rgba, radius)] = (stamp, rest[len(stamp) :], text)
        stamp, middle, text = parts
        body = b"".join(
            (
                stamp,
                string_field(_ENTITY_FRAME, name),
                string_field(_ENTITY_ID, f"robot/{name}"),
                middle,
                length_delimited(_ENTITY_TEXTS, text + string_field(_TEXT_TEXT, name)),
            )
        )
        return length_delimited(_SCENE_ENTITIES, body)

    def _copy(
        self, message: SceneUpdate, kind: tuple, entity_id: str, r: _RobotScene | None = None
    ) -> SceneEntity:
        """A new entity ``entity_id`` of ``message``, a copy of the template ``kind``; on
        ``/scene`` (``r`` given) its time stamp is set every step."""
        template = self._templates.get(kind)
        if template is None:
            template = self._templates[kind] = self._template(kind)
        entity = message.entities.add()
        entity.CopyFrom(template)
        entity.id = entity_id
        if r is not None:
            r.stamps.append(entity.timestamp)
        return entity

    def _template(self, kind: tuple) -> SceneEntity:
        """The entity of one kind of robot part without its id: ``("body", rgba, radius)``
        (on ``/scene/static``, frame-locked to the robot, which names its frame and text),
        ``("trail", rgba)``, ``("head", rgba)``, ``("reference",)``, ``("ghost", rgba)``,
        ``("link",)`` (in ``world``)."""
        length, width, height = BODY_SIZE
        stamp = timestamp(self._epoch)
        name = kind[0]
        if name == "body":
            _, rgba, radius = kind
            body = SceneEntity(frame_locked=True, timestamp=stamp)
            body.cubes.append(
                CubePrimitive(
                    pose=Pose(position=Vector3(x=0.0, y=0.0, z=height / 2), orientation=yaw(0.0)),
                    size=Vector3(x=length, y=width, z=height),
                    color=color(rgba),
                )
            )
            body.cylinders.append(
                CylinderPrimitive(  # the body the safety verdict judges: a disc of its radius
                    pose=Pose(position=Vector3(z=_BODY_DISC_HEIGHT / 2), orientation=yaw(0.0)),
                    size=Vector3(x=2 * radius, y=2 * radius, z=_BODY_DISC_HEIGHT),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=color(rgba, _BODY_ALPHA),
                )
            )
            body.arrows.append(_arrow(height, _ARROW_COLOR))
            body.texts.append(
                TextPrimitive(
                    pose=Pose(position=Vector3(x=0.0, y=0.0, z=2.5 * height), orientation=yaw(0.0)),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=color(_TEXT_COLOR),
                )
            )
            return body
        entity = SceneEntity(frame_id=WORLD_FRAME, timestamp=stamp)
        if name in ("trail", "head"):
            entity.lines.add(
                type=LinePrimitive.LINE_STRIP,
                pose=Pose(position=Vector3(), orientation=yaw(0.0)),
                thickness=_TRAIL_THICKNESS,
                points=[Point3(z=_TRAIL_Z), Point3(z=_TRAIL_Z)] if name == "head" else [],
                color=color(kind[1], _TRAIL_ALPHA),
            )
        elif name == "reference":
            entity.spheres.add(
                pose=Pose(position=Vector3(z=0.03), orientation=yaw(0.0)),
                size=Vector3(x=0.06, y=0.06, z=0.06),
                color=color(_REFERENCE_COLOR),
            )
        elif name == "ghost":
            entity.cubes.add(
                pose=Pose(position=Vector3(z=height / 2), orientation=yaw(0.0)),
                size=Vector3(x=length, y=width, z=height),
                color=color(kind[1], _GHOST_ALPHA),
            )
            entity.arrows.add().CopyFrom(_arrow(height, _ARROW_COLOR, _GHOST_ALPHA))
        else:  # "link"
            entity.lines.add(
                type=LinePrimitive.LINE_STRIP,
                pose=Pose(position=Vector3(), orientation=yaw(0.0)),
                thickness=0.02,
                points=[Point3(z=_LINK_Z), Point3(z=_LINK_Z)],
                color=color(_NAN_COLOR),
            )
        return entity

    def _add_obstacle(self, index: int, obstacle: Obstacle) -> None:
        """Obstacle ``index`` as entity ``obstacle/<index>``: on ``/scene/static``, or on
        ``/scene`` for a moving circle (its centre updated every step)."""
        moving = obstacle.kind == "moving_circle" and obstacle.velocity != (0.0, 0.0)
        message = self._scene if moving else self._static_scene
        entity = message.entities.add(
            id=f"obstacle/{index}", frame_id=WORLD_FRAME, timestamp=timestamp(self._epoch)
        )
        rgba = color(_OBSTACLE_COLOR)
        h = _OBSTACLE_HEIGHT

        def disc(x: float, y: float, diameter: float) -> Any:
            return entity.cylinders.add(
                pose=Pose(position=Vector3(x=x, y=y, z=h / 2), orientation=yaw(0.0)),
                size=Vector3(x=diameter, y=diameter, z=h),
                bottom_scale=1.0,
                top_scale=1.0,
                color=rgba,
            )

        if obstacle.kind in ("circle", "moving_circle"):
            cylinder = disc(*obstacle.center, 2 * obstacle.radius)
            if moving:
                self._moving.append((obstacle, cylinder.pose.position))
                self._stamps_extra.append(entity.timestamp)
        elif obstacle.kind == "wall":
            (x0, y0), (x1, y1) = obstacle.points
            length = math.hypot(x1 - x0, y1 - y0)
            entity.cubes.add(
                pose=Pose(
                    position=Vector3(x=(x0 + x1) / 2, y=(y0 + y1) / 2, z=h / 2),
                    orientation=yaw(math.atan2(y1 - y0, x1 - x0)),
                ),
                size=Vector3(x=length, y=obstacle.thickness, z=h),
                color=rgba,
            )
            for x, y in obstacle.points:  # its rounded ends
                disc(x, y, obstacle.thickness)
        else:  # a convex polygon: its top face as a fan of triangles, and its outline
            corners = [Point3(x=x, y=y, z=h) for x, y in obstacle.points]
            triangles = entity.triangles.add(
                pose=Pose(position=Vector3(), orientation=yaw(0.0)), color=rgba
            )
            for a, b in zip(corners[1:-1], corners[2:], strict=True):
                triangles.points.extend([corners[0], a, b])
            for z in (0.0, h):  # its outline on the ground and at the top
                entity.lines.add(
                    type=LinePrimitive.LINE_LOOP,
                    pose=Pose(position=Vector3(), orientation=yaw(0.0)),
                    thickness=0.02,
                    points=[Point3(x=x, y=y, z=z) for x, y in obstacle.points],
                    color=rgba,
                )

    def _build_static(self, scenario: Any) -> bytes:
        msg = self._static_scene  # the obstacles; the bodies are serialized already
        for root in self._roots if scenario is not None else []:
            end = float(self.info.steps) * float(self.info.dt)
            n = min(int(self.info.steps) + 1, PATH_POINTS)
            times = np.linspace(0.0, end, max(n, 2))
            poses = scenario.reference_of(root).poses(times)
            msg.entities.append(
                SceneEntity(
                    timestamp=timestamp(self._epoch),
                    frame_id=WORLD_FRAME,
                    id=f"path/{root}",
                    lines=[
                        LinePrimitive(
                            type=LinePrimitive.LINE_STRIP,
                            pose=Pose(position=Vector3(), orientation=yaw(0.0)),
                            thickness=0.01,
                            points=[Point3(x=float(p[0]), y=float(p[1]), z=0.0) for p in poses],
                            color=color(_PATH_COLOR),
                        )
                    ],
                )
            )
        return b"".join(self._bodies) + msg.SerializeToString()  # (the bodies first)

    # -- every step -----------------------------------------------------------------------

    def handle(self, name: str) -> _RobotScene:
        """What :meth:`encode` takes for robot ``name`` (its parts of the scene)."""
        return self._robots[name]

    def take_slots(self, slots: tuple[tuple[str, str, str], ...]) -> None:
        """A formation taken at this step: per follower ``(robot, slot, leader)``, the slot
        it took and the robot it follows now (``StepRecord.slots``). Its link goes to that
        leader and its ghost is labelled ``<slot> -> <leader>``."""
        for robot, slot, leader in slots:
            r = self._robots[robot]
            r.leader = leader
            r.leader_scene = self._robots.get(leader)
            if r.ghost is None:
                continue
            if r.label is None:
                r.label = r.ghost.texts.add(
                    pose=Pose(position=Vector3(z=_LABEL_Z), orientation=yaw(0.0)),
                    billboard=True,
                    font_size=12.0,
                    scale_invariant=True,
                    color=color(_TEXT_COLOR, 0.8),
                )
            r.label.text = f"{slot} -> {leader}"

    def encode(
        self, poses: list[tuple], index: int, seconds: int, nanos: int, time_s: float = 0.0
    ) -> tuple[bytes, bytes | None]:
        """Update the scene for one step and serialize it.

        Parameters
        ----------
        poses : list of tuple
            Per robot of the step, in the step's order, ``(_, handle, x, y, psi, ref_x,
            ref_y, ref_psi, tracking error)``: its :meth:`handle`, pose and reference
            (m, rad) and formation error (m).
        index : int
            Step index (trail points are stored every ``TRAIL_PERIOD``).
        seconds, nanos : int
            Log time of the step.
        time_s : float
            Scenario time of the step (s): where the moving obstacles are.

        Returns
        -------
        tuple
            The ``/scene`` message and the ``/scene/trails`` message, the latter None when no
            trail point was stored at this step.
        """
        for _, r, x, y, *_ in poses:
            r.position = (x, y)
        stored = False
        for _, r, x, y, _, ref_x, ref_y, ref_psi, error in poses:
            for stamp in r.stamps:
                stamp.seconds = seconds
                stamp.nanos = nanos
            stored = self._update_trail(r, index, x, y, seconds, nanos) or stored
            if r.reference is not None:
                r.reference.x = ref_x
                r.reference.y = ref_y
            if r.desired is not None:
                qz, qw = math.sin(ref_psi / 2.0), math.cos(ref_psi / 2.0)
                if r.label is not None:
                    r.label.pose.position.x, r.label.pose.position.y = ref_x, ref_y
                for position, orientation in (r.desired[:2], r.desired[2:]):
                    position.x = ref_x
                    position.y = ref_y
                    orientation.z = qz
                    orientation.w = qw
            if r.link is not None:
                leader = r.leader_scene
                lx, ly = leader.position if leader is not None else (math.nan, math.nan)
                a, b, rgba = r.link
                a.x = x
                a.y = y
                b.x = lx
                b.y = ly
                rgba.r, rgba.g, rgba.b, rgba.a = link_color(error)
        for stamp in self._stamps_extra:
            stamp.seconds = seconds
            stamp.nanos = nanos
        for obstacle, position in self._moving:
            position.x, position.y = (float(v) for v in obstacle.center_at(time_s))
        scene = self._scene.SerializeToString()
        return scene, (self._trails.SerializeToString() if stored else None)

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
