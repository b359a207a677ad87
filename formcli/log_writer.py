"""Write one run to one MCAP file, step by step, while the run goes.

Topics (log and publish times are simulation time in integer nanoseconds):

- ``/robots/<name>/state`` ``formcli.RobotStep``, one per robot and step;
- ``/robots/<name>/solver`` ``formcli.SolverStep``, one per robot and step;
- ``/tf`` ``foxglove.FrameTransforms``, transform ``world`` -> ``<name>`` per robot;
- ``/scene`` ``foxglove.SceneUpdate``: entities ``robot/<name>`` (body cube and heading
  arrow), ``reference/<name>`` (small sphere at the tracked reference) and, for followers,
  ``link/<name>`` (line from the follower to its leader), all in frame ``world``.

Metadata records: ``formcli.run`` and ``formcli.versions`` at open, ``formcli.result`` at close;
attachment ``scenario.yaml`` holds the scenario text. See :mod:`formcli.log_schema` for fields.

The file is written to ``.<name>.partial`` beside the target and renamed to the target on
:meth:`RunLogWriter.close`, so a finished log appears atomically; chunks are small (64 KiB) and
flushed as they complete, so a killed run leaves a readable partial file that loses little.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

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

BODY_SIZE = (0.2, 0.15, 0.1)
"""Body cube size (m): length along heading, width, height."""

_LEADER_COLOR = (0.95, 0.55, 0.1, 1.0)
_FOLLOWER_COLOR = (0.15, 0.45, 0.9, 1.0)
_ARROW_COLOR = (0.1, 0.1, 0.1, 1.0)
_REFERENCE_COLOR = (0.5, 0.5, 0.5, 0.6)
_LINK_COLOR = (0.4, 0.4, 0.4, 1.0)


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


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _yaw(psi: float) -> Quaternion:
    """Unit quaternion of a rotation by ``psi`` (rad) about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(psi / 2.0), w=math.cos(psi / 2.0))


def _color(rgba: tuple[float, float, float, float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def robot_step_message(index: int, time: float, robot: RobotStep) -> Any:
    """Build the ``formcli.RobotStep`` message of one robot at one step.

    Parameters
    ----------
    index : int
        Step number k.
    time : float
        Simulation time (s).
    robot : formcli.records.RobotStep
        The robot's record; angles in rad are stored in degrees.
    """
    x, y, psi, u, omega = (float(v) for v in np.asarray(robot.state, dtype=float))
    tau_r, tau_l = (float(v) for v in np.asarray(robot.torque, dtype=float))
    ref_x, ref_y, ref_psi = (float(v) for v in np.asarray(robot.reference, dtype=float))
    return log_schema.RobotStep(
        step=index,
        time=float(time),
        x=x,
        y=y,
        psi=psi,
        u=u,
        omega=omega,
        tau_r=tau_r,
        tau_l=tau_l,
        ref_x=ref_x,
        ref_y=ref_y,
        ref_psi=ref_psi,
        distance=float(robot.distance),
        desired_distance=float(robot.desired_distance),
        distance_error=float(robot.distance_error),
        angle_deg=math.degrees(robot.angle),
        desired_angle_deg=math.degrees(robot.desired_angle),
        angle_error_deg=math.degrees(robot.angle_error),
    )


def solver_step_message(index: int, robot: RobotStep) -> Any:
    """Build the ``formcli.SolverStep`` message of one robot's QP; solve time in ms."""
    s = robot.solve
    return log_schema.SolverStep(
        step=index,
        status=str(s.status),
        converged=bool(s.converged),
        iterations=int(s.iterations),
        residual=float(s.residual),
        solve_time_ms=float(s.solve_time) * 1e3,
    )


def frame_transforms(step: StepRecord) -> FrameTransforms:
    """Transforms ``world`` -> ``<name>`` for every robot: translation (x, y, 0), yaw psi."""
    stamp = _timestamp(sim_ns(step.time))
    msg = FrameTransforms()
    for robot in step.robots:
        x, y, psi = (float(v) for v in robot.state[:3])
        msg.transforms.append(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=robot.name,
                translation=Vector3(x=x, y=y, z=0.0),
                rotation=_yaw(psi),
            )
        )
    return msg


def scene_update(step: StepRecord, leaders: dict[str, str | None]) -> SceneUpdate:
    """Scene of one step: body and heading, reference point, and follower-leader links.

    Parameters
    ----------
    step : StepRecord
        Every robot at this step.
    leaders : dict[str, str | None]
        Robot name -> name of its leader (None for the root leader).
    """
    stamp = _timestamp(sim_ns(step.time))
    positions = {r.name: (float(r.state[0]), float(r.state[1])) for r in step.robots}
    msg = SceneUpdate()
    for robot in step.robots:
        x, y, psi = (float(v) for v in robot.state[:3])
        leader = leaders.get(robot.name)
        body_rgba = _LEADER_COLOR if leader is None else _FOLLOWER_COLOR
        length, width, height = BODY_SIZE
        msg.entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=WORLD_FRAME,
                id=f"robot/{robot.name}",
                cubes=[
                    CubePrimitive(
                        pose=Pose(position=Vector3(x=x, y=y, z=height / 2), orientation=_yaw(psi)),
                        size=Vector3(x=length, y=width, z=height),
                        color=_color(body_rgba),
                    )
                ],
                arrows=[
                    ArrowPrimitive(
                        pose=Pose(position=Vector3(x=x, y=y, z=height), orientation=_yaw(psi)),
                        shaft_length=0.25,
                        shaft_diameter=0.02,
                        head_length=0.08,
                        head_diameter=0.05,
                        color=_color(_ARROW_COLOR),
                    )
                ],
            )
        )
        rx, ry = float(robot.reference[0]), float(robot.reference[1])
        msg.entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=WORLD_FRAME,
                id=f"reference/{robot.name}",
                spheres=[
                    SpherePrimitive(
                        pose=Pose(position=Vector3(x=rx, y=ry, z=0.03), orientation=_yaw(0.0)),
                        size=Vector3(x=0.06, y=0.06, z=0.06),
                        color=_color(_REFERENCE_COLOR),
                    )
                ],
            )
        )
        if leader is not None and leader in positions:
            lx, ly = positions[leader]
            msg.entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id=WORLD_FRAME,
                    id=f"link/{robot.name}",
                    lines=[
                        LinePrimitive(
                            type=LinePrimitive.LINE_STRIP,
                            pose=Pose(position=Vector3(), orientation=_yaw(0.0)),
                            thickness=0.01,
                            points=[Point3(x=x, y=y, z=0.05), Point3(x=lx, y=ly, z=0.05)],
                            color=_color(_LINK_COLOR),
                        )
                    ],
                )
            )
    return msg


def run_metadata(info: RunInfo) -> dict[str, str]:
    """String values of the ``formcli.run`` metadata record."""
    robots = [asdict(r) for r in info.robots]
    return {
        "scenario_name": str(info.scenario_name),
        "scenario_path": str(info.scenario_path),
        "solver": str(info.solver),
        "solver_options": json.dumps(info.solver_options, sort_keys=True, default=str),
        "dt": repr(float(info.dt)),
        "planned_steps": str(int(info.steps)),
        "robots": json.dumps(robots),
    }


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

    Notes
    -----
    Used as a context manager, an exception inside the ``with`` block closes the log with
    status ``"aborted"`` (``"interrupted"`` for ``KeyboardInterrupt``) and still publishes it;
    leaving the block normally without :meth:`close` closes it as ``"completed"``. The step
    count is then the number of steps written.
    """

    def __init__(self, path: Path, info: RunInfo, force: bool = False) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise IsADirectoryError(f"log path {self.path} is a directory")
        if self.path.exists() and not force:
            raise FileExistsError(f"log file {self.path} exists (use --force to overwrite)")
        self.partial_path = partial_path(self.path)
        self.info = info
        self.steps_written = 0
        self._closed = False
        self._leaders = {r.name: r.leader for r in info.robots}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.partial_path, "wb")
        try:
            self._writer = Writer(
                self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD
            )
            self._writer.start(profile="", library=f"{LIBRARY_IDENTIFIER} formcli/{__version__}")
            self._writer.add_metadata(RUN_METADATA, run_metadata(info))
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
            self._file.flush()
        except BaseException:
            self._file.close()
            self.partial_path.unlink(missing_ok=True)
            raise

    def _register_channels(self) -> dict[str, int]:
        schema_ids: dict[str, int] = {}

        def channel(topic: str, message_class: Any) -> int:
            name = message_class.DESCRIPTOR.full_name
            if name not in schema_ids:
                fds = build_file_descriptor_set(message_class)
                schema_ids[name] = self._writer.register_schema(
                    name=name, encoding=SchemaEncoding.Protobuf, data=fds.SerializeToString()
                )
            return self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema_ids[name]
            )

        channels: dict[str, int] = {}
        for robot in self.info.robots:
            channels[state_topic(robot.name)] = channel(
                state_topic(robot.name), log_schema.RobotStep
            )
            channels[solver_topic(robot.name)] = channel(
                solver_topic(robot.name), log_schema.SolverStep
            )
        channels[TF_TOPIC] = channel(TF_TOPIC, FrameTransforms)
        channels[SCENE_TOPIC] = channel(SCENE_TOPIC, SceneUpdate)
        return channels

    def _write(self, topic: str, message: Any, log_time: int, sequence: int) -> None:
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=log_time,
            publish_time=log_time,
            data=message.SerializeToString(),
            sequence=sequence,
        )

    def write_step(self, step: StepRecord) -> None:
        """Append every robot's records of one control step.

        Parameters
        ----------
        step : StepRecord
            Log time of all its messages is ``round(step.time * 1e9)`` ns (simulation time).
        """
        if self._closed:
            raise RuntimeError(f"run log {self.path} is closed")
        ns = sim_ns(step.time)
        seq = int(step.index)
        for robot in step.robots:
            topic = state_topic(robot.name)
            if topic not in self._channels:
                raise KeyError(f"robot {robot.name!r} is not in the run info")
            self._write(topic, robot_step_message(step.index, step.time, robot), ns, seq)
            self._write(solver_topic(robot.name), solver_step_message(step.index, robot), ns, seq)
        self._write(TF_TOPIC, frame_transforms(step), ns, seq)
        self._write(SCENE_TOPIC, scene_update(step, self._leaders), ns, seq)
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
    "RunLogWriter",
    "partial_path",
    "sim_ns",
    "solver_topic",
    "state_topic",
]
