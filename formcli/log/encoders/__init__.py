"""Encoders of a run log's topics, one module per concern, and :class:`StepEncoder` over them.

- :mod:`.records`: ``/robots/<name>/state`` and ``/robots/<name>/solver`` (plot records);
- :mod:`.transforms`: ``/tf``;
- :mod:`.scene`: ``/scene/static``, ``/scene`` and ``/scene/trails``;
- :mod:`.events`: ``/events`` (solver, policy and torque-limit events; collisions and
  speed or turn-rate limits exceeded);
- :mod:`.metadata`: the ``formcli.run`` metadata record;
- :mod:`.fleet`: ``/fleet`` and its ``/scene``, the fleet layout (``log: {layout: fleet}``)
  instead of the per-robot records, ``/tf`` and the per-robot scene;
- :mod:`.columns`: a step's records read into arrays once, which the records, the fleet
  layout and the events are encoded from (numpy over the fleet, not Python per robot).

The file's life cycle (``.partial``, locking, finalising) is :mod:`formcli.log.writer`'s.
"""

from __future__ import annotations

from typing import Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from formcli.log import schema as log_schema
from formcli.log.encoders.columns import StepColumns
from formcli.log.encoders.events import LIMIT_TOLERANCE, EventEncoder, SafetyEventEncoder
from formcli.log.encoders.fleet import FLEET_TOPIC, FleetEncoder
from formcli.log.encoders.metadata import parse_scenario, run_metadata, torque_limits
from formcli.log.encoders.records import RobotRecords, StepRecords
from formcli.log.encoders.scene import (
    BODY_SIZE,
    LINK_ERROR_SCALE,
    PATH_POINTS,
    TRAIL_PERIOD,
    TRAIL_POINTS,
    SceneEncoder,
    link_color,
)
from formcli.log.encoders.transforms import TransformEncoder
from formcli.log.topics import (
    EVENTS_TOPIC,
    SCENE_TOPIC,
    STATIC_SCENE_TOPIC,
    TF_TOPIC,
    TRAILS_TOPIC,
    sim_ns,
)
from formcli.records import RunInfo, StepRecord


class StepEncoder:
    """Encode a run's steps into the messages of its log: topic, schema and serialized bytes.

    One encoder serves one run (it keeps the trails and the torque-limit state between steps):
    :class:`formcli.log.writer.RunLogWriter` writes its output to MCAP and
    :class:`formcli.log.live.LiveServer` sends the same bytes over the Foxglove WebSocket protocol.

    Parameters
    ----------
    info : RunInfo
        The run; its scenario text gives the reference path and the torque limits.
    epoch_ns : int
        The log's epoch (ns since 1970-01-01 UTC): every timestamp in the messages is the
        epoch plus the scenario time (:mod:`formcli.log.epoch`).
    """

    def __init__(self, info: RunInfo, epoch_ns: int = 0) -> None:
        self.info = info
        self.epoch_ns = int(epoch_ns)
        scenario = parse_scenario(info)
        self.torque_limits = torque_limits(scenario)
        self._events = EventEncoder(self.torque_limits)
        self._safety_events = SafetyEventEncoder(info)
        self._fleet = FleetEncoder(info) if info.log_layout == "fleet" else None
        if self._fleet is not None:  # the static scene without the bodies; no /tf
            self._scene = SceneEncoder(info, scenario, self.epoch_ns, bodies=False)
            return
        names = [r.name for r in info.robots]
        self._records = {name: RobotRecords(name) for name in names}  # (their topics)
        self._step_records = StepRecords()
        self._reader = StepColumns(names)
        self._tf = TransformEncoder(names)
        self._scene = SceneEncoder(info, scenario, self.epoch_ns)
        # per robot, in the run info's order: its topics, transform and scene parts
        self._slots = [
            (
                self._records[name].state_topic,
                self._records[name].solver_topic,
                self._tf.handle(name),
                self._scene.handle(name),
            )
            for name in names
        ]

    def channels(self) -> list[tuple[str, Any]]:
        """``(topic, message class)`` of every channel, in registration order."""
        if self._fleet is not None:
            return [
                (FLEET_TOPIC, log_schema.FleetStep),
                (SCENE_TOPIC, SceneUpdate),
                (STATIC_SCENE_TOPIC, SceneUpdate),
                (EVENTS_TOPIC, Log),
            ]
        out: list[tuple[str, Any]] = []
        for r in self._records.values():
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

    def log_time(self, time: float) -> int:
        """Log time (ns) of scenario time ``time`` (s): the epoch plus ``round(time * 1e9)``."""
        return self.epoch_ns + sim_ns(time)

    def static_messages(self) -> list[tuple[str, bytes]]:
        """Messages logged once at scenario time 0: ``[(STATIC_SCENE_TOPIC, bytes)]``."""
        return [(STATIC_SCENE_TOPIC, self._scene.static)]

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
        ns = self.log_time(step.time)
        seconds, nanos = divmod(ns, 1_000_000_000)
        if self._fleet is not None:
            return self._encode_fleet(step, seconds, nanos)
        index = int(step.index)
        columns = self._reader.columns(step)  # (KeyError for a robot not in the run info)
        states, solvers, derived = self._step_records.encode(index, step.time, columns)
        slots = self._slots
        out: list[tuple[str, bytes]] = []
        poses = []
        state, reference = columns.state, columns.reference
        for at, state_data, solver_data, x, y, psi, ref_x, ref_y, ref_psi, error in zip(
            columns.at.tolist(),
            states,
            solvers,
            state[:, 0].tolist(),
            state[:, 1].tolist(),
            state[:, 2].tolist(),
            reference[:, 0].tolist(),
            reference[:, 1].tolist(),
            reference[:, 2].tolist(),
            derived["error"],
            strict=True,
        ):
            state_topic, solver_topic, tf, scene = slots[at]
            out.append((state_topic, state_data))
            out.append((solver_topic, solver_data))
            poses.append((tf, scene, x, y, psi, ref_x, ref_y, ref_psi, error))
        events: list[Log] = []
        self._events.fleet(
            events,
            step,
            columns.torque,
            columns.converged,
            columns.policy,
            columns.at,
            len(slots),
        )
        for text in step.events:  # formation changes (formcli.loop.schedule)
            events.append(Log(level=Log.INFO, name="formation", message=text))
        self._safety_events.step(events, step, self._reader.in_run_order(columns.state, columns.at))
        self._tf.update(poses, seconds, nanos)
        if step.slots:
            self._scene.take_slots(step.slots)
        scene, trails = self._scene.encode(poses, index, seconds, nanos, step.time)
        out.append((TF_TOPIC, self._tf.serialize()))
        out.append((SCENE_TOPIC, scene))
        if trails is not None:
            out.append((TRAILS_TOPIC, trails))
        return out + self._stamped(events, seconds, nanos)

    def _encode_fleet(self, step: StepRecord, seconds: int, nanos: int) -> list[tuple[str, bytes]]:
        """``encode`` in the fleet layout: ``/fleet``, ``/scene``, then any ``/events``; the
        step's records are read into arrays once (``FleetEncoder.columns``) for all three."""
        assert self._fleet is not None
        columns = self._fleet.columns(step)
        fleet, scene = self._fleet.encode(step, seconds, nanos, columns)
        events: list[Log] = []
        count = len(self._fleet.names)
        self._events.fleet(
            events, step, columns.torque, columns.converged, columns.policy, columns.at, count
        )
        for text in step.events:
            events.append(Log(level=Log.INFO, name="formation", message=text))
        state = self._fleet.reader.in_run_order(columns.state, columns.at)
        self._safety_events.step(events, step, state)
        out = [(FLEET_TOPIC, fleet), (SCENE_TOPIC, scene)]
        return out + self._stamped(events, seconds, nanos)

    @staticmethod
    def _stamped(events: list[Log], seconds: int, nanos: int) -> list[tuple[str, bytes]]:
        """``/events`` messages of ``events``, stamped with the step's time."""
        out = []
        for event in events:
            event.timestamp.seconds = seconds
            event.timestamp.nanos = nanos
            out.append((EVENTS_TOPIC, event.SerializeToString()))
        return out


__all__ = [
    "BODY_SIZE",
    "LIMIT_TOLERANCE",
    "LINK_ERROR_SCALE",
    "PATH_POINTS",
    "TRAIL_PERIOD",
    "TRAIL_POINTS",
    "StepEncoder",
    "link_color",
    "run_metadata",
    "torque_limits",
]
