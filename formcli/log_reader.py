"""Read a formcli run log (MCAP) back into numpy arrays, and summarize it.

Messages are decoded with the protobuf schemas stored in the file
(``mcap_protobuf.decoder.DecoderFactory``), never with the writer's classes, so any log that
Foxglove can read can be read here. A file without a valid footer and summary (a killed run,
usually still named ``.<name>.partial``) is read linearly as far as it goes; the reader stops
quietly at the truncated tail and reports ``finished=False``.
"""

from __future__ import annotations

import io
import json
import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from formcli.log_writer import (
    RESULT_METADATA,
    RUN_METADATA,
    SCENARIO_ATTACHMENT,
    SKIPPED,
    VERSIONS_METADATA,
    solver_topic,
    state_topic,
)
from formcli.records import RobotInfo, RunInfo, RunSummary
from formcli.verdict import FormationVerdict, Tolerance, VerdictTracker

MCAP_MAGIC = b"\x89MCAP0\r\n"


class LogError(ValueError):
    """The file is not an MCAP file, or not a formcli run log."""


@dataclass(frozen=True)
class RobotLog:
    """Every logged step of one robot; ``k`` is the number of steps read.

    Attributes
    ----------
    info : RobotInfo
        Static description of the robot.
    step : np.ndarray
        Shape (k,), int64, step numbers.
    time : np.ndarray
        Shape (k,), simulation time (s).
    state : np.ndarray
        Shape (k, 5): x (m), y (m), psi (rad), u (m/s), omega (rad/s).
    torque : np.ndarray
        Shape (k, 2): tau_r, tau_l (N·m).
    reference : np.ndarray
        Shape (k, 3): reference x (m), y (m), psi (rad).
    distance, desired_distance, distance_error : np.ndarray
        Shape (k,), metres; NaN for the root leader.
    angle_deg, desired_angle_deg, angle_error_deg : np.ndarray
        Shape (k,), degrees; NaN for the root leader.
    tracking_error : np.ndarray
        Shape (k,), metres: distance from the position to the reference position (for a
        follower its formation position error); NaN in logs written before the field existed.
    converged : np.ndarray
        Shape (k,), bool.
    iterations : np.ndarray
        Shape (k,), int64.
    residual : np.ndarray
        Shape (k,), solver residual.
    solve_time_ms : np.ndarray
        Shape (k,), wall-clock solve time (ms).
    status : list[str]
        Length k, solver status text.
    policy : list[str]
        Length k, failure policy used at each step ("" when none).
    """

    info: RobotInfo
    step: np.ndarray
    time: np.ndarray
    state: np.ndarray
    torque: np.ndarray
    reference: np.ndarray
    distance: np.ndarray
    desired_distance: np.ndarray
    distance_error: np.ndarray
    angle_deg: np.ndarray
    desired_angle_deg: np.ndarray
    angle_error_deg: np.ndarray
    tracking_error: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    solve_time_ms: np.ndarray
    status: list[str]
    policy: list[str]

    @property
    def name(self) -> str:
        """Robot name."""
        return self.info.name

    @property
    def role(self) -> str:
        """``"leader"`` or ``"follower"``."""
        return self.info.role

    @property
    def leader(self) -> str | None:
        """Name of the robot it follows; None for the root leader."""
        return self.info.leader


@dataclass(frozen=True)
class RunLog:
    """A run log as read from disk.

    Attributes
    ----------
    path : Path
        The file read.
    info : RunInfo
        Run metadata (``scenario_text`` from the ``scenario.yaml`` attachment, "" if absent).
    result : RunSummary | None
        How the run ended; None when the file is unfinished.
    finished : bool
        True when the file has a valid footer and summary and a ``formcli.result`` record.
    robots : dict[str, RobotLog]
        Per-robot arrays, in the order of ``info.robots``.
    topics : dict[str, str]
        Topic -> schema name, for every channel in the file.
    torque_limits : tuple[np.ndarray, np.ndarray] | None
        ``(min, max)`` wheel torque limits (N·m, shape (2,): right, left; ``-inf``/``inf``
        when unbounded) from the ``formcli.run`` metadata; None when the log does not say.
    """

    path: Path
    info: RunInfo
    result: RunSummary | None
    finished: bool
    robots: dict[str, RobotLog]
    topics: dict[str, str]
    torque_limits: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def steps(self) -> int:
        """Number of control steps read (steps complete for every robot)."""
        return next((len(r.time) for r in self.robots.values()), 0)


@dataclass
class _Collected:
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    topics: dict[str, str]
    messages: dict[str, dict[int, Any]]


def _is_numeric(topic: str, schema_name: str) -> bool:
    """Whether a channel carries the per-robot records the reader turns into arrays."""
    return (topic.endswith("/state") and schema_name == "formcli.RobotStep") or (
        topic.endswith("/solver") and schema_name == "formcli.SolverStep"
    )


def _ends_with_magic(stream: IO[bytes]) -> bool:
    stream.seek(0, io.SEEK_END)
    if stream.tell() < 2 * len(MCAP_MAGIC):
        return False
    stream.seek(-len(MCAP_MAGIC), io.SEEK_END)
    return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


def _collect_seeking(stream: IO[bytes]) -> _Collected | None:
    """Read a complete file through its summary; None when it has no valid summary."""
    if not _ends_with_magic(stream):
        return None
    stream.seek(0)
    try:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            return None
        topics = {}
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            topics[channel.topic] = schema.name if schema is not None else ""
        col = _Collected(
            metadata={m.name: dict(m.metadata) for m in reader.iter_metadata()},
            attachments={a.name: a.data for a in reader.iter_attachments()},
            topics=topics,
            messages={},
        )
        wanted = sorted(t for t, name in topics.items() if _is_numeric(t, name))
        if wanted:
            for _, channel, _, decoded in reader.iter_decoded_messages(
                topics=wanted, log_time_order=False
            ):
                col.messages.setdefault(channel.topic, {})[int(decoded.step)] = decoded
    except Exception:  # no usable summary or index: read linearly instead
        return None
    return col


def _records_until_tail(stream: IO[bytes]) -> Iterator[Any]:
    """Records of a stream in file order, stopping quietly where the file is cut short."""
    it = iter(StreamReader(stream, skip_magic=False).records)
    while True:
        try:
            record = next(it)
        except StopIteration:
            return
        except Exception:  # truncated or garbled tail (EndOfFile, struct or zstd errors)
            return
        yield record


def _collect_streaming(stream: IO[bytes]) -> _Collected:
    """Read a file linearly, as far as it goes."""
    factory: McapDecoderFactory = DecoderFactory()
    col = _Collected(metadata={}, attachments={}, topics={}, messages={})
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    for record in _records_until_tail(stream):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            schema = schemas.get(record.schema_id)
            col.topics[record.topic] = schema.name if schema is not None else ""
        elif isinstance(record, Metadata):
            col.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            col.attachments[record.name] = record.data
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None or not _is_numeric(channel.topic, col.topics[channel.topic]):
                continue
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(
                    channel.message_encoding, schemas.get(channel.schema_id)
                )
            decoder = decoders[channel.id]
            if decoder is None:
                continue
            decoded = decoder(record.data)
            col.messages.setdefault(channel.topic, {})[int(decoded.step)] = decoded
    return col


def _run_info(col: _Collected, path: Path) -> RunInfo:
    run = col.metadata.get(RUN_METADATA)
    if run is None:
        raise LogError(f"{path} is an MCAP file but not a formcli run log (no {RUN_METADATA})")
    try:
        robots = tuple(
            RobotInfo(
                name=str(r["name"]),
                role=str(r["role"]),
                leader=None if r["leader"] is None else str(r["leader"]),
                mass=float(r["mass"]),
                wheel_radius=float(r["wheel_radius"]),
                half_axle=float(r["half_axle"]),
                inertia=float(r["inertia"]),
            )
            for r in json.loads(run["robots"])
        )
        return RunInfo(
            scenario_name=run["scenario_name"],
            scenario_text=col.attachments.get(SCENARIO_ATTACHMENT, b"").decode("utf-8"),
            scenario_path=run["scenario_path"],
            solver=run["solver"],
            solver_options=json.loads(run["solver_options"]),
            dt=float(run["dt"]),
            steps=int(run["planned_steps"]),
            robots=robots,
            versions=dict(col.metadata.get(VERSIONS_METADATA, {})),
            tolerance=_tolerance(run),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{path}: malformed {RUN_METADATA} metadata ({exc!r})") from exc


def _tolerance(run: dict) -> Tolerance:
    """The run's formation tolerance; the defaults for logs written before it was recorded."""
    if "formation_tolerance" not in run:
        return Tolerance()
    values = json.loads(run["formation_tolerance"])
    tolerance = Tolerance(**{k: float(values[k]) for k in asdict(Tolerance())})
    if not all(math.isfinite(v) and v >= 0 for v in asdict(tolerance).values()):
        raise ValueError(f"formation_tolerance {values} is not a set of finite values >= 0")
    return tolerance


def _verdict(log: RunLog) -> FormationVerdict:
    """The formation verdict of the steps the log holds (``formcli.verdict``)."""
    followers = [name for name, r in log.robots.items() if r.leader is not None]
    tracker = VerdictTracker(followers, log.info.tolerance)
    for name in followers:
        r = log.robots[name]
        for t, d, a in zip(r.time, r.distance_error, r.angle_error_deg, strict=True):
            tracker.add(float(t), name, float(d), float(a))
    end = max((float(r.time[-1]) for r in log.robots.values() if r.time.size), default=0.0)
    return tracker.verdict(end)


def _run_summary(col: _Collected, path: Path) -> RunSummary | None:
    res = col.metadata.get(RESULT_METADATA)
    if res is None:
        return None
    try:
        extra = json.loads(res["extra"]) if "extra" in res else {}
        return RunSummary(
            status=res["status"],
            steps=int(res["steps"]),
            message=res.get("message", ""),
            extra=extra,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{path}: malformed {RESULT_METADATA} metadata ({exc!r})") from exc


def _robot_log(info: RobotInfo, steps: list[int], states: dict, solves: dict) -> RobotLog:
    st = [states[k] for k in steps]
    so = [solves[k] for k in steps]

    def col(msgs: list[Any], *fields: str) -> np.ndarray:
        arr = np.array([[getattr(m, f) for f in fields] for m in msgs], dtype=float)
        arr = arr.reshape(len(msgs), len(fields))
        return arr[:, 0] if len(fields) == 1 else arr

    return RobotLog(
        info=info,
        step=np.array(steps, dtype=np.int64),
        time=col(st, "time"),
        state=col(st, "x", "y", "psi", "u", "omega"),
        torque=col(st, "tau_r", "tau_l"),
        reference=col(st, "ref_x", "ref_y", "ref_psi"),
        distance=col(st, "distance"),
        desired_distance=col(st, "desired_distance"),
        distance_error=col(st, "distance_error"),
        angle_deg=col(st, "angle_deg"),
        desired_angle_deg=col(st, "desired_angle_deg"),
        angle_error_deg=col(st, "angle_error_deg"),
        tracking_error=_tracking_error(st),
        converged=np.array([bool(m.converged) for m in so], dtype=bool),
        iterations=np.array([int(m.iterations) for m in so], dtype=np.int64),
        residual=col(so, "residual"),
        solve_time_ms=col(so, "solve_time_ms"),
        status=[str(m.status) for m in so],
        policy=[str(getattr(m, "policy", "")) for m in so],
    )


def _tracking_error(msgs: list[Any]) -> np.ndarray:
    if msgs and not any(f.name == "tracking_error" for f in msgs[0].DESCRIPTOR.fields):
        return np.full(len(msgs), np.nan)
    return np.array([float(m.tracking_error) for m in msgs], dtype=float)


def _torque_limits(col: _Collected) -> tuple[np.ndarray, np.ndarray] | None:
    text = col.metadata.get(RUN_METADATA, {}).get("torque_limits")
    if not text:
        return None
    try:
        limits = json.loads(text)
        if limits is None:
            return None
        lo = np.array([-np.inf if v is None else float(v) for v in limits["min"]], dtype=float)
        hi = np.array([np.inf if v is None else float(v) for v in limits["max"]], dtype=float)
    except (KeyError, TypeError, ValueError):
        return None
    return lo, hi


def read_log(path: str | Path) -> RunLog:
    """Read a formcli run log.

    Parameters
    ----------
    path : str or Path
        An MCAP file written by :class:`formcli.log_writer.RunLogWriter`, finished or not.

    Returns
    -------
    RunLog
        Metadata, result and per-robot arrays. Only steps logged for every robot (state and
        solver) are kept, so all arrays have the same length ``k``.

    Raises
    ------
    LogError
        The file is not an MCAP file, or not a formcli run log.
    """
    path = Path(path)
    with path.open("rb") as stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise LogError(f"{path} is not an MCAP file")
        stream.seek(0)
        col = _collect_seeking(stream)
        complete = col is not None
        if col is None:
            stream.seek(0)
            col = _collect_streaming(stream)
    info = _run_info(col, path)
    result = _run_summary(col, path) if complete else None
    finished = result is not None

    names = [r.name for r in info.robots]
    per_robot = {
        n: (col.messages.get(state_topic(n), {}), col.messages.get(solver_topic(n), {}))
        for n in names
    }
    common: set[int] | None = None
    for states, solves in per_robot.values():
        both = set(states) & set(solves)
        common = both if common is None else common & both
    steps = sorted(common or ())
    robots = {r.name: _robot_log(r, steps, *per_robot[r.name]) for r in info.robots}
    return RunLog(
        path=path,
        info=info,
        result=result,
        finished=finished,
        robots=robots,
        topics=col.topics,
        torque_limits=_torque_limits(col),
    )


def _range(values: np.ndarray) -> list[float | None]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return [None, None]
    return [float(finite.min()), float(finite.max())]


def _last(values: np.ndarray) -> float | None:
    if values.size == 0 or not np.isfinite(values[-1]):
        return None
    return float(values[-1])


def _stat(values: np.ndarray, fn: Any) -> float | None:
    return float(fn(values)) if values.size else None


def summarize(log: RunLog) -> dict:
    """Summarize a run log as a JSON-able dict.

    Parameters
    ----------
    log : RunLog
        As returned by :func:`read_log`.

    Returns
    -------
    dict
        Keys ``scenario``, ``solver``, ``steps`` (steps read), ``dt`` (s), ``status``
        (``"completed"``, ``"interrupted"``, ``"aborted"`` or ``"unfinished"``), ``finished``,
        ``robots`` (per robot: ``role``, ``leader``, ``tau_r``/``tau_l`` [min, max] (N·m),
        ``speed`` [min, max] (m/s), ``omega`` [min, max] (rad/s), ``final_distance_error_m``,
        ``final_angle_error_deg``; the final errors are None for the root leader) and
        ``solver_stats`` pooled over every robot's QP of every step (``solve_time_ms``:
        ``median``, ``p99``, ``max``; ``iterations``: ``median``, ``max``; ``not_converged``;
        ``policy_uses``: policy -> robot-steps). Robots a solver did not run for (status
        ``"skipped"``: after the robot whose failure aborted the run) are left out of
        ``solver_stats``. Statistics of an empty log are None. ``formation`` is the formation
        verdict of the steps read (``FormationVerdict.to_json``: ``reached``,
        ``tolerance``, per follower ``settled_at_s``, ``max_distance_error_after_m``,
        ``max_angle_error_after_deg``).
    """
    robots: dict[str, dict] = {}
    for name, r in log.robots.items():
        root = r.leader is None
        robots[name] = {
            "role": r.role,
            "leader": r.leader,
            "tau_r": _range(r.torque[:, 0]),
            "tau_l": _range(r.torque[:, 1]),
            "speed": _range(r.state[:, 3]),
            "omega": _range(r.state[:, 4]),
            "final_distance_error_m": None if root else _last(r.distance_error),
            "final_angle_error_deg": None if root else _last(r.angle_error_deg),
        }
    all_robots = list(log.robots.values())
    solved = [np.array([s != SKIPPED for s in r.status], dtype=bool) for r in all_robots]

    def pooled(values: list[np.ndarray], dtype: type) -> np.ndarray:
        """One robot field of every QP a solver ran for, all robots in a row."""
        kept = [v[m] for v, m in zip(values, solved, strict=True)]
        return np.concatenate(kept or [np.zeros(0, dtype=dtype)])

    times = pooled([r.solve_time_ms for r in all_robots], float)
    iters = pooled([r.iterations for r in all_robots], np.int64)
    converged = pooled([r.converged for r in all_robots], bool)
    return {
        "scenario": log.info.scenario_name,
        "solver": log.info.solver,
        "steps": int(log.steps),
        "dt": float(log.info.dt),
        "status": log.result.status if log.result is not None else "unfinished",
        "finished": bool(log.finished),
        "robots": robots,
        "solver_stats": {
            "solve_time_ms": {
                "median": _stat(times, np.median),
                "p99": _stat(times, lambda v: np.percentile(v, 99)),
                "max": _stat(times, np.max),
            },
            "iterations": {
                "median": _stat(iters, np.median),
                "max": int(iters.max()) if iters.size else None,
            },
            "not_converged": int(np.count_nonzero(~converged)),
            "policy_uses": dict(
                sorted(
                    Counter(
                        p
                        for r in all_robots
                        for p, status in zip(r.policy, r.status, strict=True)
                        if p and status != SKIPPED  # older logs gave skipped robots "abort"
                    ).items()
                )
            ),
        },
        "message": log.result.message if log.result is not None else "",
        "formation": _verdict(log).to_json(),
    }


__all__ = ["LogError", "RobotLog", "RunLog", "read_log", "summarize"]
