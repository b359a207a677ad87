"""Read a formcli run log (MCAP) back into numpy arrays, and summarize it.

Messages are decoded with the protobuf schemas stored in the file
(``mcap_protobuf.decoder.DecoderFactory``), never with the writer's classes, so any log that
Foxglove can read can be read here. A file without a valid footer and summary (a killed run,
usually still named ``.<name>.partial``) is read linearly as far as it goes; the reader stops
quietly at the truncated tail and reports ``finished=False``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import stat
from collections import Counter, namedtuple
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.exceptions import EndOfFile
from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

from formcli.errors import counted
from formcli.log.topics import (
    RESULT_METADATA,
    RUN_METADATA,
    SCENARIO_ATTACHMENT,
    SKIPPED,
    VERSIONS_METADATA,
    log_epoch_ns,
    solver_topic,
    state_topic,
)
from formcli.records import (
    DEFAULT_RADIUS_M,
    Obstacle,
    RobotInfo,
    RunInfo,
    RunSummary,
    solver_failed,
)
from formcli.safety import SafetyTracker, bodies
from formcli.verdict import Tolerance, VerdictTracker

MCAP_MAGIC = b"\x89MCAP0\r\n"

MAX_RECORD = 256 << 20
"""Largest MCAP record read (bytes; formcli's chunks are about 64 KiB): a garbled length
cannot make the reader load a whole file."""

MAX_STEP_NUMBER = 2**63 - 1
"""Largest step number read (the messages' ``step`` is a uint64; steps are held as int64):
a message beyond it is skipped and counted."""

MAX_CHUNK_BYTES = 16 << 20
"""Largest chunk read once decompressed (16 MiB; formcli's are about 64 KiB, the mcap tools'
default is 4 MiB): a larger one is reported as a corrupt chunk and skipped, so that a small
file cannot expand to gigabytes in memory."""

MAX_CHUNK_EXPANSION = 1000
"""Largest ratio of a chunk's decompressed size to its compressed size, for chunks above
1 MiB decompressed (formcli's chunks compress about 5:1): a chunk of zeros or of one
message repeated compresses far beyond it and would cost minutes to read for nothing."""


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
    slack : np.ndarray
        Shape (k, 4): the slacks of the QP's safety rows, speed (m/s), turn rate (rad/s),
        robots (m) and obstacles (m), 0 where kept (and in logs written before them).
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
    slack: np.ndarray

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
    problems : tuple of str
        What could not be read (corrupt messages or parts, foreign schemas, odd metadata).
    log_epoch_ns : int
        The log's epoch (ns since 1970-01-01 UTC): log time = epoch + scenario time; 0 for
        logs written before the epoch existed. The arrays hold scenario time.
    """

    path: Path
    info: RunInfo
    result: RunSummary | None
    finished: bool
    robots: dict[str, RobotLog]
    topics: dict[str, str]
    torque_limits: tuple[np.ndarray, np.ndarray] | None = None
    problems: tuple[str, ...] = ()
    log_epoch_ns: int = 0

    @property
    def steps(self) -> int:
        """Number of control steps read (steps complete for every robot)."""
        return next((len(r.time) for r in self.robots.values()), 0)


@dataclass
class _Collected:
    """What a scan of a file found besides the messages."""

    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    topics: dict[str, str]
    complete: bool = False  # the footer was read: the file was closed by its writer
    problems: list[str] = field(default_factory=list)
    bad_chunks: list[int] = field(default_factory=list)  # offsets of chunks that were skipped
    fleet_names: tuple[Any, list[str]] | None = None  # (run metadata, its robots' names)


_STATE_FIELDS = (
    "step time x y psi u omega tau_r tau_l ref_x ref_y ref_psi distance desired_distance "
    "distance_error angle_deg desired_angle_deg angle_error_deg"
).split()
_SOLVER_FIELDS = ("step", "status", "converged", "iterations", "residual", "solve_time_ms")
_STRING_FIELDS = {"status", "policy"}

SLACK_FIELDS = ("speed_slack_mps", "turn_slack_radps", "robots_slack_m", "obstacles_slack_m")
"""The safety slacks of ``formcli.SolverStep``, the columns of ``RobotLog.slack``."""


FLEET_TOPIC = "/fleet"
"""The fleet layout's topic (``formcli.FleetStep``, :mod:`formcli.log.encoders.fleet`)."""

_FLEET_SCHEMA = "formcli.FleetStep"


def _is_numeric(topic: str, schema_name: str) -> bool:
    """Whether a channel carries the per-robot records the reader turns into arrays (or,
    in a fleet log, every robot's in one message a step)."""
    return (
        (topic.endswith("/state") and schema_name == "formcli.RobotStep")
        or (topic.endswith("/solver") and schema_name == "formcli.SolverStep")
        or (topic == FLEET_TOPIC and schema_name == _FLEET_SCHEMA)
    )


class _Fields:
    """What the readers ask of a message's ``DESCRIPTOR``: its fields' names."""

    def __init__(self, names: list[str]) -> None:
        self.fields_by_name = dict.fromkeys(names)


def _view_class(name: str, fields: list[str]) -> type:
    """A light record of one robot cut out of a ``formcli.FleetStep`` (the attributes of a
    per-robot message), so that one reading code serves both layouts."""
    view = namedtuple(name, fields)  # type: ignore[misc]  # noqa: PYI024
    view.DESCRIPTOR = _Fields(fields)  # type: ignore[attr-defined]
    return view


_STATE_VIEW = _view_class("FleetRobotState", ["step", *_STATE_FIELDS[1:], "tracking_error"])
_SOLVER_VIEW = _view_class("FleetRobotSolver", [*_SOLVER_FIELDS, "policy", *SLACK_FIELDS])


def _fleet_problem(message: Any, robots: int) -> str | None:
    """Why a decoded ``formcli.FleetStep`` cannot be used (a field missing, arrays not one
    entry per robot of the run), or None."""
    fields = message.DESCRIPTOR.fields_by_name
    wanted = [*_STATE_VIEW._fields[1:], *_SOLVER_VIEW._fields[1:]]
    missing = [f for f in ("step", *wanted) if f not in fields]
    if missing:
        return f"lacks the fields {', '.join(missing)}"
    wrong = [f for f in wanted if f != "time" and len(getattr(message, f)) != robots]
    if wrong:
        found = len(getattr(message, wrong[0]))
        return f"has {found} entries of {wrong[0]}, not one per robot ({robots})"
    return None


def _fleet_records(message: Any, step: int, names: list[str]) -> Any:
    """The per-robot records ``(topic, step, record)`` of one ``formcli.FleetStep``: each
    robot's state then solver record, as the per-robot layout logs them."""
    count = len(names)
    time = [float(message.time)] * count
    steps = [step] * count
    state = zip(steps, time, *(getattr(message, f) for f in _STATE_VIEW._fields[2:]), strict=True)
    solver = zip(steps, *(getattr(message, f) for f in _SOLVER_VIEW._fields[1:]), strict=True)
    make_state, make_solver = _STATE_VIEW._make, _SOLVER_VIEW._make
    for name, st, so in zip(names, state, solver, strict=True):
        yield state_topic(name), make_state(st)
        yield solver_topic(name), make_solver(so)


def _schema_problem(topic: str, message: Any) -> str | None:
    """Why a decoded record of ``topic`` cannot be used (missing or mistyped fields), or None."""
    wanted = _STATE_FIELDS if topic.endswith("/state") else _SOLVER_FIELDS
    fields = message.DESCRIPTOR.fields_by_name
    missing = [f for f in wanted if f not in fields]
    if missing:
        return f"lacks the fields {', '.join(missing)}"
    for name in wanted:
        f = fields[name]
        is_string = f.cpp_type == f.CPPTYPE_STRING
        if is_string != (name in _STRING_FIELDS) or f.cpp_type == f.CPPTYPE_MESSAGE:
            return f"has the field {name} of another type"
        if getattr(f, "is_repeated", False) or getattr(f, "label", 0) == f.LABEL_REPEATED:
            return f"has the field {name} repeated"
    return None


def _scan(path: Path, on_record: Any, col: _Collected | None = None) -> _Collected:
    """Read a log linearly, in file order, calling ``on_record(topic, step, message)`` for
    every readable per-robot record (:func:`_records_of`); memory does not grow with the
    file.

    Raises
    ------
    LogError
        The file cannot be opened, or it is not an MCAP file.
    """
    col = col if col is not None else _Collected(metadata={}, attachments={}, topics={})
    for topic, step, message in _records_of(path, col):
        on_record(topic, step, message)
    return col


def _records_of(path: Path, col: _Collected) -> Iterator[tuple[str, int, Any]]:
    """Every readable per-robot record ``(topic, step, message)`` of a log, in file order
    (a fleet log's ``/fleet`` messages cut into per-robot records), the file open while it
    is read.

    Metadata, attachments and channels are collected into ``col`` as they come; what cannot
    be read (a message that does not decode, a channel with another program's schema, a
    corrupt part of the file) is skipped and said in ``problems``. A truncated tail (a
    killed run) ends the records quietly with ``complete`` false.

    Raises
    ------
    LogError
        The file cannot be opened, or it is not an MCAP file (at the first record asked).
    """
    try:
        stream = path.open("rb")
    except OSError as exc:
        raise LogError(f"{path}: cannot read the log ({exc.strerror or exc})") from None
    with stream:
        try:
            head = stream.read(len(MCAP_MAGIC))
            size = os.fstat(stream.fileno()).st_size
        except OSError as exc:
            raise LogError(f"{path}: cannot read the log ({exc.strerror or exc})") from None
        if head != MCAP_MAGIC:
            raise LogError(f"{path} is not an MCAP file")
        stream.seek(0)
        yield from _scan_stream(stream, size, col)


def _scan_stream(stream: IO[bytes], size: int, col: _Collected) -> Iterator[tuple[str, int, Any]]:
    factory: McapDecoderFactory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    checked: set[int] = set()  # channels whose schema was checked on a decoded message
    undecodable: Counter[str] = Counter()
    out_of_range: Counter[str] = Counter()
    fleet_skipped = 0  # fleet messages that do not fit the run (the first is said)
    for record in _records(stream, size, col, col.bad_chunks):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            if record.id in channels:
                continue  # repeated in the summary section
            channels[record.id] = record
            schema = schemas.get(record.schema_id)
            col.topics[record.topic] = schema.name if schema is not None else ""
        elif isinstance(record, Metadata):
            col.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            col.attachments[record.name] = record.data
        elif isinstance(record, Footer):
            col.complete = True
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None or not _is_numeric(channel.topic, col.topics[channel.topic]):
                continue
            if channel.id not in decoders:
                decoders[channel.id] = _decoder(factory, channel, schemas, col.problems)
            decoder = decoders[channel.id]
            if decoder is None:
                continue
            try:
                decoded = decoder(record.data)
                step = int(decoded.step)
            except Exception:  # a corrupt message: skip it, count it
                undecodable[channel.topic] += 1
                continue
            if not 0 <= step <= MAX_STEP_NUMBER:  # (a uint64 beyond numpy's int64 steps)
                out_of_range[channel.topic] += 1
                continue
            if channel.topic == FLEET_TOPIC:
                names = _fleet_names(col)
                problem = None if names is None else _fleet_problem(decoded, len(names))
                if names is None or problem is not None:
                    if not fleet_skipped:
                        why = f"no {RUN_METADATA} metadata before it" if names is None else problem
                        col.problems.append(f"{channel.topic}: the message of step {step} {why}")
                    fleet_skipped += 1
                    continue
                for topic, view in _fleet_records(decoded, step, names):
                    yield topic, step, view
                continue
            if channel.id not in checked:
                problem = _schema_problem(channel.topic, decoded)
                if problem is not None:
                    col.problems.append(
                        f"{channel.topic}: its schema {problem} (another program's log?); its "
                        "messages are skipped"
                    )
                    decoders[channel.id] = None
                    continue
                checked.add(channel.id)
            yield channel.topic, step, decoded
    if fleet_skipped:
        col.problems.append(f"{counted(fleet_skipped, 'message')} of {FLEET_TOPIC} skipped")
    for topic, n in sorted(undecodable.items()):
        col.problems.append(f"{n} message(s) of {topic} could not be decoded and were skipped")
    for topic, n in sorted(out_of_range.items()):
        col.problems.append(
            f"{n} message(s) of {topic} have a step number beyond {MAX_STEP_NUMBER} and were "
            "skipped"
        )


def _fleet_names(col: _Collected) -> list[str] | None:
    """The robots of the run in the order of a ``formcli.FleetStep``'s arrays (the
    ``formcli.run`` metadata's ``robots``), or None before that metadata (or unreadable)."""
    run = col.metadata.get(RUN_METADATA)
    if run is None:
        return None
    if col.fleet_names is not None and col.fleet_names[0] is run:
        return col.fleet_names[1]
    try:
        names = [str(r["name"]) for r in json.loads(run["robots"])]
    except (KeyError, TypeError, ValueError):
        return None
    col.fleet_names = (run, names)
    return names


def _chunk_problems(col: _Collected, read: int, last: int, result: RunSummary | None) -> list[str]:
    """What the corrupt chunks of a scan cost, said as it is: the chunks skipped, and how
    many steps are missing (none when the chunks held no step the reader needs).

    Parameters
    ----------
    col : _Collected
        The scan, with the offsets of the chunks it skipped.
    read : int
        Steps read whole (every robot's records).
    last : int
        The largest step number read whole; -1 when none was.
    result : RunSummary or None
        How the run ended (its step count is the steps the log should hold); None for an
        unfinished log, whose steps after the last one read are not known.
    """
    if not col.bad_chunks:
        return []
    n = len(col.bad_chunks)
    skipped = (
        f"{counted(n, 'corrupt chunk')} (the first at about byte {col.bad_chunks[0]}) could "
        f"not be read and {'was' if n == 1 else 'were'} skipped"
    )
    if result is not None:
        missing = max(result.steps, last + 1) - read
        where = f"of the {counted(max(result.steps, last + 1), 'step')} the run logged"
    else:
        missing = last + 1 - read
        where = "up to the last one read (the log is unfinished)"
    if missing <= 0:
        return [f"{skipped}; no step {where} is missing"]
    verb = "is" if missing == 1 else "are"
    return [f"{skipped}; {counted(missing, 'step')} {where} {verb} missing"]


def _records(stream: IO[bytes], size: int, col: _Collected, bad_chunks: list[int]) -> Any:
    """The records of a file in order, those of each chunk in place of the chunk; a corrupt
    chunk is skipped (its offset put in ``bad_chunks``), a truncated tail ends quietly and
    garbled framing ends with a problem said in ``col.problems``."""
    reader = StreamReader(
        stream,
        skip_magic=False,
        emit_chunks=True,
        validate_crcs=True,
        record_size_limit=min(max(size, 1 << 20), MAX_RECORD),
    )
    records = iter(reader.records)
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except EndOfFile:  # a killed run: the tail is cut short
            return
        except Exception as exc:  # garbled framing: keep what came before it
            col.problems.append(
                f"the file is unreadable from about byte {stream.tell()} of {size} "
                f"({_short(exc)}); what comes before it is used"
            )
            return
        if not isinstance(record, Chunk):
            yield record
            continue
        try:
            inner = breakup_chunk(_decompressed(record), validate_crc=True)
        except Exception:  # bad compression, checksum or size: skip this chunk only
            bad_chunks.append(stream.tell())
            continue
        yield from inner


def _decompressed(chunk: Chunk) -> Chunk:
    """``chunk`` with its records decompressed, within :data:`MAX_CHUNK_BYTES` and
    :data:`MAX_CHUNK_EXPANSION` (a ``ValueError`` beyond them, before decompressing)."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"chunk of {size} bytes decompressed; at most {MAX_CHUNK_BYTES}")
    if size > (1 << 20) and size > MAX_CHUNK_EXPANSION * max(1, len(chunk.data)):
        raise ValueError(f"chunk expands {size / max(1, len(chunk.data)):.0f} times")
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if len(data) != size:
        raise ValueError(f"chunk decompresses to {len(data)} bytes, not the {size} it says")
    return dataclasses.replace(chunk, compression="", data=data)


def _decoder(
    factory: McapDecoderFactory, channel: Channel, schemas: dict[int, Schema], problems: list
) -> Any:
    try:
        decoder = factory.decoder_for(channel.message_encoding, schemas.get(channel.schema_id))
    except Exception as exc:  # a schema that does not parse
        problems.append(f"{channel.topic}: its schema cannot be read ({_short(exc)}); skipped")
        return None
    if decoder is None:
        problems.append(f"{channel.topic}: no decoder for its encoding; skipped")
    return decoder


def _short(exc: BaseException, limit: int = 160) -> str:
    """``Type: message`` of an exception, cut to ``limit`` characters."""
    text = f"{type(exc).__name__}: {exc}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _scenario_text(col: _Collected) -> str:
    data = col.attachments.get(SCENARIO_ATTACHMENT, b"")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        col.problems.append(
            f"the {SCENARIO_ATTACHMENT} attachment is not UTF-8 text (byte {exc.start}); "
            "undecodable bytes are replaced"
        )
        return data.decode("utf-8", errors="replace")


def _run_info(col: _Collected, path: Path) -> RunInfo:
    run = col.metadata.get(RUN_METADATA)
    if run is None:
        if col.problems:
            raise LogError(
                f"{path}: no {RUN_METADATA} metadata could be read; " + "; ".join(col.problems)
            )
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
                **_body_fields(r),
            )
            for r in json.loads(run["robots"])
        )
        return RunInfo(
            scenario_name=run["scenario_name"],
            scenario_text=_scenario_text(col),
            scenario_path=run["scenario_path"],
            solver=run["solver"],
            solver_options=json.loads(run["solver_options"]),
            dt=float(run["dt"]),
            steps=int(run["planned_steps"]),
            robots=robots,
            versions=dict(col.metadata.get(VERSIONS_METADATA, {})),
            tolerance=_tolerance(run),
            obstacles=tuple(Obstacle.from_json(o) for o in json.loads(run.get("obstacles", "[]"))),
            log_layout=str(run.get("log_layout", "per_robot")),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{path}: malformed {RUN_METADATA} metadata ({_short(exc)})") from exc


def _body_fields(robot: dict) -> dict:
    """A robot's ``radius`` (m), ``speed_limits`` (m/s) and ``turn_rate_limit`` (rad/s) from
    the log; logs written before they existed give the default radius and no limits."""
    limits = robot.get("speed_limits")
    turn = robot.get("turn_rate_limit")
    return {
        "radius": float(robot.get("radius", DEFAULT_RADIUS_M)),
        "speed_limits": None if limits is None else (float(limits[0]), float(limits[1])),
        "turn_rate_limit": None if turn is None else float(turn),
    }


def _tolerance(run: dict) -> Tolerance:
    """The run's formation tolerance; the defaults for logs written before it was recorded."""
    if "formation_tolerance" not in run:
        return Tolerance()
    values = json.loads(run["formation_tolerance"])
    tolerance = Tolerance(**{k: float(values[k]) for k in asdict(Tolerance())})
    if not all(math.isfinite(v) and v >= 0 for v in asdict(tolerance).values()):
        raise ValueError(f"formation_tolerance {values} is not a set of finite values >= 0")
    return tolerance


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
        raise LogError(f"{path}: malformed {RESULT_METADATA} metadata ({_short(exc)})") from exc


_STATE_COLUMNS = (
    "time x y psi u omega tau_r tau_l ref_x ref_y ref_psi distance desired_distance "
    "distance_error angle_deg desired_angle_deg angle_error_deg tracking_error"
).split()
_SOLVER_COLUMNS = ("converged", "residual", "solve_time_ms", *SLACK_FIELDS)


class _Rows:
    """One topic's records as rows of numbers, kept as they are read: a decoded message
    takes about 1 KB, its row 8 bytes a value (``read_log``'s memory is that of the arrays it
    returns, not of the messages). A step logged twice keeps its last record."""

    def __init__(self, is_state: bool, first: Any) -> None:
        fields = first.DESCRIPTOR.fields_by_name
        columns = _STATE_COLUMNS if is_state else _SOLVER_COLUMNS
        # (fields older logs lack: tracking_error NaN, the slacks 0)
        self.columns = [(name, name in fields) for name in columns]
        self.missing = math.nan if is_state else 0.0
        self.is_state = is_state
        self.steps: list[int] = []
        self.values = np.empty((64, len(columns)))
        self.status: list[str] = []
        self.policy: list[str] = []
        self.iterations: list[int] = []  # (exact: a uint64 count need not fit a float)

    def add(self, step: int, message: Any) -> None:
        n = len(self.steps)
        if n == len(self.values):
            self.values = np.concatenate([self.values, np.empty_like(self.values)])
        missing = self.missing
        self.values[n] = [getattr(message, f) if has else missing for f, has in self.columns]
        self.steps.append(step)
        if not self.is_state:
            self.status.append(str(message.status))
            self.policy.append(str(getattr(message, "policy", "")))
            self.iterations.append(int(message.iterations))

    def last_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The steps logged, sorted, and the row of each step's last record."""
        steps = np.asarray(self.steps, dtype=np.int64)
        unique, first_from_end = np.unique(steps[::-1], return_index=True)
        return unique, len(steps) - 1 - first_from_end


def _steps_of(rows: _Rows | None) -> np.ndarray:
    return np.zeros(0, dtype=np.int64) if rows is None else rows.last_rows()[0]


def _select(rows: _Rows | None, steps: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The values (k, width) of the records of ``steps`` (sorted, all logged) and their
    rows."""
    if rows is None or not steps.size:
        return np.zeros((0, width)), np.zeros(0, dtype=np.int64)
    unique, last = rows.last_rows()
    picked = last[np.searchsorted(unique, steps)]
    return rows.values[picked], picked


def _robot_log(
    info: RobotInfo, steps: np.ndarray, states: _Rows | None, solves: _Rows | None
) -> RobotLog:
    st, _ = _select(states, steps, len(_STATE_COLUMNS))
    so, picked = _select(solves, steps, len(_SOLVER_COLUMNS))
    rows = picked.tolist()
    return RobotLog(
        info=info,
        step=steps.astype(np.int64, copy=True),
        **_fields_of(st, so, solves, rows),
    )


def _fields_of(st: np.ndarray, so: np.ndarray, solves: _Rows | None, rows: list[int]) -> dict:
    """:class:`RobotLog`'s arrays (but ``info`` and ``step``) of the state rows ``st`` (k,
    state columns) and solver rows ``so`` (k, solver columns), the texts and counts of
    ``solves``' rows ``rows``; the first axis is a robot's steps or a step's robots."""

    def col(*fields: str) -> np.ndarray:
        out = st[:, [_STATE_COLUMNS.index(f) for f in fields]]
        return np.ascontiguousarray(out[:, 0] if len(fields) == 1 else out)

    def solver(field_name: str) -> np.ndarray:
        return np.ascontiguousarray(so[:, _SOLVER_COLUMNS.index(field_name)])

    return {
        "time": col("time"),
        "state": col("x", "y", "psi", "u", "omega"),
        "torque": col("tau_r", "tau_l"),
        "reference": col("ref_x", "ref_y", "ref_psi"),
        "distance": col("distance"),
        "desired_distance": col("desired_distance"),
        "distance_error": col("distance_error"),
        "angle_deg": col("angle_deg"),
        "desired_angle_deg": col("desired_angle_deg"),
        "angle_error_deg": col("angle_error_deg"),
        "tracking_error": col("tracking_error"),
        "converged": solver("converged").astype(bool),
        "iterations": np.array(
            [] if solves is None else [solves.iterations[i] for i in rows], dtype=np.int64
        ),
        "residual": solver("residual"),
        "solve_time_ms": solver("solve_time_ms"),
        "status": [] if solves is None else [solves.status[i] for i in rows],
        "policy": [] if solves is None else [solves.policy[i] for i in rows],
        "slack": np.ascontiguousarray(so[:, len(_SOLVER_COLUMNS) - len(SLACK_FIELDS) :]),
    }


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


def log_path_problem(path: Path) -> str | None:
    """Why ``path`` cannot be read as a log (missing, a directory, a FIFO, a name too long
    ...), as one sentence naming it; None when it is a regular file."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return f"{path}: the file does not exist; check the path"
    except OSError as exc:
        return f"{path}: cannot read the log ({exc.strerror or exc})"
    if stat.S_ISDIR(st.st_mode):
        return f"{path} is a directory; give an MCAP log written by `formcli run`"
    if not stat.S_ISREG(st.st_mode):
        return f"{path} is not a regular file; give an MCAP log written by `formcli run`"
    return None


def _dt_problem(info: RunInfo) -> list[str]:
    if math.isfinite(info.dt) and info.dt > 0:
        return []
    return [f"{RUN_METADATA} metadata: dt {info.dt!r} is not a positive number of seconds"]


def read_log(path: str | Path) -> RunLog:
    """Read a formcli run log.

    Parameters
    ----------
    path : str or Path
        An MCAP file written by :class:`formcli.log.writer.RunLogWriter`, finished or not.

    Returns
    -------
    RunLog
        Metadata, result and per-robot arrays. Only steps logged for every robot (state and
        solver) are kept, so all arrays have the same length ``k``. What could not be read
        (corrupt messages or parts of the file, another program's schemas) is skipped and
        listed in ``problems``.

    Raises
    ------
    LogError
        The file cannot be read, is not an MCAP file, or not a formcli run log.
    """
    path = Path(path)
    rows: dict[str, _Rows] = {}

    def keep(topic: str, step: int, message: Any) -> None:
        found = rows.get(topic)
        if found is None:
            found = rows[topic] = _Rows(topic.endswith("/state"), message)
        found.add(step, message)

    col = _scan(path, keep)
    info = _run_info(col, path)
    result = _run_summary(col, path) if col.complete else None
    finished = result is not None

    names = [r.name for r in info.robots]
    per_robot = {n: (rows.get(state_topic(n)), rows.get(solver_topic(n))) for n in names}
    common: np.ndarray | None = None
    for states, solves in per_robot.values():
        both = np.intersect1d(_steps_of(states), _steps_of(solves))
        common = both if common is None else np.intersect1d(common, both)
    steps = np.zeros(0, dtype=np.int64) if common is None else common
    robots = {r.name: _robot_log(r, steps, *per_robot[r.name]) for r in info.robots}
    return RunLog(
        path=path,
        info=info,
        result=result,
        finished=finished,
        robots=robots,
        topics=col.topics,
        torque_limits=_torque_limits(col),
        problems=tuple(
            col.problems
            + _chunk_problems(col, steps.size, int(steps[-1]) if steps.size else -1, result)
            + _dt_problem(info)
        ),
        log_epoch_ns=log_epoch_ns(col.metadata.get(RUN_METADATA, {})),
    )


EXACT_VALUES = 1 << 16
"""Solve times kept exactly per summary; beyond, quantiles come from a histogram."""

QUANTILE_RELATIVE_ERROR = 1e-3
"""Largest relative error of a solve-time quantile once more than ``EXACT_VALUES`` are seen."""

_GAMMA = (1 + QUANTILE_RELATIVE_ERROR) / (1 - QUANTILE_RELATIVE_ERROR)
_LOW, _HIGH = 1e-9, 1e9  # histogram range (ms); values outside are clipped to it
_BINS = int(math.ceil(math.log(_HIGH / _LOW) / math.log(_GAMMA))) + 1


class _Quantiles:
    """Median, 99th percentile and maximum of a stream of non-negative numbers (ms).

    Exact (numpy's median and linear percentile) up to ``EXACT_VALUES`` values; beyond, a
    histogram of logarithmic bins of relative width ``QUANTILE_RELATIVE_ERROR``, so memory
    stays bounded however many values come.
    """

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._n = 0
        self._counts: np.ndarray | None = None
        self._zeros = 0
        self._nan = False
        self._min = math.inf
        self._max = -math.inf

    def add(self, values: np.ndarray) -> None:
        values = np.asarray(values, dtype=float)
        if values.size == 0:
            return
        self._n += values.size
        finite = values[~np.isnan(values)]
        self._nan |= finite.size < values.size
        if finite.size:
            self._min = min(self._min, float(finite.min()))
            self._max = max(self._max, float(finite.max()))
        if self._counts is None:
            self._parts.append(values)
            if self._n > EXACT_VALUES:
                parts, self._parts = self._parts, []
                self._counts = np.zeros(_BINS, dtype=np.int64)
                for part in parts:
                    self._bin(part)
        else:
            self._bin(values)

    def _bin(self, values: np.ndarray) -> None:
        assert self._counts is not None
        values = values[~np.isnan(values)]
        positive = values[values > 0]
        self._zeros += values.size - positive.size
        index = np.floor(np.log(np.clip(positive, _LOW, _HIGH) / _LOW) / math.log(_GAMMA))
        np.add.at(self._counts, np.clip(index.astype(np.int64), 0, _BINS - 1), 1)

    def _at_rank(self, k: int, cumulative: np.ndarray) -> float:
        if k < self._zeros:
            return 0.0
        b = int(np.searchsorted(cumulative, k - self._zeros, side="right"))
        value = _LOW * _GAMMA**b * (1 + _GAMMA) / 2  # the bin's middle
        return min(max(value, self._min), self._max)

    def quantile(self, q: float) -> float | None:
        """The ``q`` quantile (0..1), numpy's linear method; None without values."""
        if self._n == 0:
            return None
        if self._counts is None:
            values = np.concatenate(self._parts)
            return float(np.median(values) if q == 0.5 else np.percentile(values, 100 * q))
        if self._nan:
            return math.nan
        cumulative = np.cumsum(self._counts)
        n = int(cumulative[-1]) + self._zeros
        pos = (n - 1) * q
        lo, hi = int(math.floor(pos)), int(math.ceil(pos))
        a, b = self._at_rank(lo, cumulative), self._at_rank(hi, cumulative)
        return a + (b - a) * (pos - lo)

    def maximum(self) -> float | None:
        if self._n == 0:
            return None
        if self._counts is None:
            return float(np.max(np.concatenate(self._parts)))
        return math.nan if self._nan else self._max


LIMIT_TOLERANCE_NM = 1e-8
"""How far (N·m) a torque may pass its limit and still be at it: the SDN meets the torque rows
to its tolerance (1e-9 absolute and relative on the residual), so an applied torque can
exceed a 0.5 N·m limit by a few 1e-9 (``inspect --json``'s ``at_torque_limit``)."""


def at_limit(
    ranges: list[float | None], low: float, high: float, tolerance: float = LIMIT_TOLERANCE_NM
) -> list[bool]:
    """``[min at the lower limit, max at the upper limit]`` of a torque range: within
    ``tolerance`` (N·m) of the limit, either side (a limit of ``-inf``/``inf``: never)."""
    lo, hi = ranges
    return [
        lo is not None and math.isfinite(low) and abs(lo - low) <= tolerance,
        hi is not None and math.isfinite(high) and abs(hi - high) <= tolerance,
    ]


class _RobotSummary:
    """Ranges and final formation errors of one robot, fed in step order."""

    def __init__(self, info: RobotInfo) -> None:
        self.info = info
        self.ranges = {key: [math.inf, -math.inf] for key in ("tau_r", "tau_l", "speed", "omega")}
        self.final = (math.nan, math.nan)  # distance error (m), angle error (deg)

    def add(self, columns: dict[str, np.ndarray], distance_error: float, angle: float) -> None:
        for key, values in columns.items():
            finite = values[np.isfinite(values)]
            if finite.size:
                r = self.ranges[key]
                r[0] = min(r[0], float(finite.min()))
                r[1] = max(r[1], float(finite.max()))
        self.final = (distance_error, angle)

    def result(self, limits: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
        root = self.info.leader is None

        def pair(key: str) -> list[float | None]:
            lo, hi = self.ranges[key]
            return [None, None] if lo > hi else [lo, hi]

        def last(value: float) -> float | None:
            return float(value) if math.isfinite(value) else None

        extra = {}
        if limits is not None:
            extra["at_torque_limit"] = {
                key: at_limit(pair(key), float(limits[0][i]), float(limits[1][i]))
                for i, key in enumerate(("tau_r", "tau_l"))
            }
        return {
            "role": self.info.role,
            "leader": self.info.leader,
            "tau_r": pair("tau_r"),
            "tau_l": pair("tau_l"),
            "speed": pair("speed"),
            "omega": pair("omega"),
            "final_distance_error_m": None if root else last(self.final[0]),
            "final_angle_error_deg": None if root else last(self.final[1]),
            **extra,
        }


class _Summary:
    """The summary of a run log, fed per robot with blocks of consecutive steps."""

    def __init__(self, info: RunInfo) -> None:
        self.info = info
        self.robots = {r.name: _RobotSummary(r) for r in info.robots}
        self.steps = 0
        self.times = _Quantiles()
        self.iterations: Counter[int] = Counter()
        self.not_converged = 0
        self.policy_uses: Counter[str] = Counter()
        followers = [r.name for r in info.robots if r.leader is not None]
        self.verdict = VerdictTracker(followers, info.tolerance)
        self.safety = SafetyTracker(bodies(info), info.obstacles)
        self.end_s = 0.0  # time of the last step added (s)

    def add_positions(
        self, time: np.ndarray, xy: np.ndarray, speed: np.ndarray, omega: np.ndarray
    ) -> None:
        """Every robot's positions of a block of consecutive steps, for the safety verdict:
        ``time`` (k,) s, ``xy`` (k, n, 2) m, ``speed`` and ``omega`` (k, n) m/s and rad/s,
        robots in the run info's order."""
        self.safety.add(time, xy, speed, omega)

    def add_errors(
        self,
        time: np.ndarray,
        names: tuple[str, ...],
        distance_error: np.ndarray,
        angle_error: np.ndarray,
    ) -> None:
        """The robots' formation errors of a block of consecutive steps, for the formation
        verdict: ``time`` (k,) s, ``distance_error`` (m) and ``angle_error`` (deg) (k, n),
        robots in the order of ``names`` (the root leader's are left out)."""
        self.verdict.add_steps(time, names, distance_error, angle_error)

    def add(
        self,
        name: str,
        time: np.ndarray,
        state: np.ndarray,
        converged: np.ndarray,
        iterations: np.ndarray,
        solve_time_ms: np.ndarray,
        status: list[str],
        policy: list[str],
    ) -> None:
        """One robot's block of consecutive steps: ``time`` (s) shape (k,), ``state`` shape
        (k, 6) tau_r, tau_l, u, omega, distance error (m), angle error (deg); the others
        shape (k,). Its formation errors are judged by :meth:`add_errors`, every robot's
        block at once."""
        if state.shape[0] == 0:
            return
        self.end_s = max(self.end_s, float(time[-1]))
        columns = dict(zip(("tau_r", "tau_l", "speed", "omega"), state.T[:4], strict=True))
        self.robots[name].add(
            columns,
            float(state[-1, 4]),
            float(state[-1, 5]),
        )
        solved = np.array([s != SKIPPED for s in status], dtype=bool)
        self.times.add(solve_time_ms[solved])
        values, counts = np.unique(iterations[solved], return_counts=True)
        self.iterations.update(dict(zip(values.tolist(), counts.tolist(), strict=True)))
        self.not_converged += sum(
            solver_failed(bool(c), p)
            for c, p, s in zip(converged.tolist(), policy, status, strict=True)
            if s != SKIPPED
        )
        used = (p for p, s in zip(policy, status, strict=True) if p and s != SKIPPED)
        self.policy_uses.update(used)  # older logs gave skipped robots "abort": not counted

    def _iterations_median(self) -> float | None:
        n = sum(self.iterations.values())
        if n == 0:
            return None
        wanted = ((n - 1) // 2, n // 2)
        found: list[int] = []
        seen = 0
        for value in sorted(self.iterations):
            count = self.iterations[value]
            for rank in wanted:
                if seen <= rank < seen + count:
                    found.append(value)
            seen += count
        return (found[0] + found[1]) / 2

    def result(
        self,
        log_result: RunSummary | None,
        finished: bool,
        problems: list[str],
        torque_limits: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> dict:
        dt = float(self.info.dt)
        status = log_result.status if log_result is not None else "unfinished"
        return {
            "scenario": self.info.scenario_name,
            "solver": self.info.solver,
            "steps": int(self.steps),
            "dt": dt if math.isfinite(dt) else None,
            "status": status,
            "finished": bool(finished),
            "robots": {name: r.result(torque_limits) for name, r in self.robots.items()},
            "solver_stats": {
                "solve_time_ms": {
                    "median": self.times.quantile(0.5),
                    "p99": self.times.quantile(0.99),
                    "max": self.times.maximum(),
                },
                "iterations": {
                    "median": self._iterations_median(),
                    "max": max(self.iterations) if self.iterations else None,
                },
                "not_converged": self.not_converged,
                "policy_uses": dict(sorted(self.policy_uses.items())),
            },
            "message": log_result.message if log_result is not None else "",
            "formation": self._formation(log_result, status),
            "safety": self.safety.verdict().to_json(),
            "problems": list(problems),
        }

    def _formation(self, log_result: RunSummary | None, status: str) -> dict:
        """The verdict judged from the records, with the phases of a formation schedule as
        the run judged them (its result metadata: ``phases``) when it had one."""
        out = self.verdict.verdict(self.end_s, status).to_json()
        stored = {} if log_result is None else log_result.extra.get("formation", {})
        if isinstance(stored, dict) and "phases" in stored:
            out["phases"] = stored["phases"]
        return out


def summarize(log: RunLog) -> dict:
    """Summarize a run log as a JSON-able dict.

    Parameters
    ----------
    log : RunLog
        As returned by :func:`read_log`.

    Returns
    -------
    dict
        Keys ``scenario``, ``solver``, ``steps`` (steps read), ``dt`` (s; None when the log's
        is not a number), ``status`` (``"completed"``, ``"interrupted"``, ``"aborted"`` or
        ``"unfinished"``), ``finished``, ``robots`` (per robot: ``role``, ``leader``,
        ``tau_r``/``tau_l`` [min, max] (N·m), ``speed`` [min, max] (m/s), ``omega`` [min,
        max] (rad/s), ``final_distance_error_m``, ``final_angle_error_deg``; the final errors
        are None for the root leader; ``at_torque_limit`` when the log has torque limits:
        ``tau_r``/``tau_l`` [min, max] each True when within :data:`LIMIT_TOLERANCE_NM` of
        its limit, the solver's tolerance, so that 0.5000000013 reads as at 0.5) and
        ``solver_stats`` pooled over every robot's QP of every step (``solve_time_ms``:
        ``median``, ``p99``, ``max``; ``iterations``: ``median``, ``max``; ``not_converged``:
        QPs the run's solver did not solve, those a fallback solved for it included,
        ``records.solver_failed``; ``policy_uses``: policy -> robot-steps),
        ``message`` and ``problems`` (what could not be read). Robots a solver did not run
        for (status ``"skipped"``: after the robot whose failure aborted the run) are left out
        of ``solver_stats``. Statistics of an empty log are None. Solve-time quantiles are
        exact up to ``EXACT_VALUES`` QPs, within ``QUANTILE_RELATIVE_ERROR`` beyond.
        ``formation`` is the formation verdict of the steps read
        (``FormationVerdict.to_json``: ``reached``, ``tolerance``, per follower
        ``settled_at_s``, ``max_distance_error_after_m``, ``max_angle_error_after_deg``).
    """
    summary = _Summary(log.info)
    summary.steps = log.steps
    robots = list(log.robots.values())
    names = tuple(log.robots)
    for start in range(0, log.steps, _BLOCK):
        block = slice(start, start + _BLOCK)
        states = np.stack([r.state[block] for r in robots], axis=1)  # (k, n, 5)
        summary.add_positions(
            robots[0].time[block], states[:, :, :2], states[:, :, 3], states[:, :, 4]
        )
        summary.add_errors(
            robots[0].time[block],
            names,
            np.stack([r.distance_error[block] for r in robots], axis=1),
            np.stack([r.angle_error_deg[block] for r in robots], axis=1),
        )
    for name, r in log.robots.items():
        columns = np.column_stack(
            [r.torque, r.state[:, 3], r.state[:, 4], r.distance_error, r.angle_error_deg]
        )
        summary.add(
            name, r.time, columns, r.converged, r.iterations, r.solve_time_ms, r.status, r.policy
        )
    return summary.result(log.result, log.finished, list(log.problems), log.torque_limits)


_BLOCK = 256
"""Most steps gathered before they are added to a streamed summary."""

_BLOCK_RECORDS = 1 << 14
"""Most robot-steps gathered before they are added (a decoded record takes about 1 KB: at
10,000 robots, 256 steps would hold 5 GB); a block holds at least one step."""

_PENDING = 64
"""Most steps awaiting the records of every robot (a truncated or reordered file)."""


class _CompleteSteps:
    """Groups a file's records into complete steps (every robot's state and solver record),
    in order: each step once, when its last record came; at most ``_PENDING`` steps wait."""

    def __init__(self, info: RunInfo) -> None:
        self.topics = [(r.name, state_topic(r.name), solver_topic(r.name)) for r in info.robots]
        self.wanted_topics = {t for _, st, so in self.topics for t in (st, so)}
        self.wanted = len(self.wanted_topics)
        self.pending: dict[int, dict[str, Any]] = {}
        self.last = -1

    def add(self, topic: str, step: int, message: Any) -> dict[str, Any] | None:
        """The records (topic -> message) of ``step`` when ``message`` completes it."""
        if step <= self.last or topic not in self.wanted_topics:
            return None  # a step already given, or not a robot of the run
        records = self.pending.setdefault(step, {})
        records[topic] = message
        if len(records) == self.wanted:
            del self.pending[step]
            if all(k < step for k in self.pending):  # steps come in order: older ones are gone
                self.pending.clear()
            self.last = step
            return records
        if len(self.pending) > _PENDING:
            del self.pending[min(self.pending)]
        return None


class _StepStream:
    """Adds a file's complete steps (:class:`_CompleteSteps`) to a :class:`_Summary` in
    blocks; memory is bounded by ``_BLOCK`` steps and ``_BLOCK_RECORDS`` robot-steps."""

    def __init__(self) -> None:
        self.summary: _Summary | None = None
        self.steps: _CompleteSteps | None = None
        self.block: list[dict[str, Any]] = []

    @property
    def last(self) -> int:
        """The last complete step (-1 before the first)."""
        return -1 if self.steps is None else self.steps.last

    def record(self, topic: str, step: int, message: Any) -> None:
        if self.steps is None:
            return  # no run info yet (not a formcli log)
        records = self.steps.add(topic, step, message)
        if records is not None:
            self.block.append(records)
            if len(self.block) >= self.block_steps:
                self.flush()

    def start(self, info: RunInfo) -> None:
        self.summary = _Summary(info)
        self.steps = _CompleteSteps(info)
        self.topics = self.steps.topics
        self.block_steps = max(1, min(_BLOCK, _BLOCK_RECORDS // max(1, len(self.topics))))
        self._column = {r.name: i for i, r in enumerate(info.robots)}
        self._names = tuple(r.name for r in info.robots)

    def flush(self) -> None:
        block, self.block = self.block, []
        if not block or self.summary is None:
            return
        self.summary.steps += len(block)
        positions = np.empty((len(block), len(self.topics), 4))  # x, y, u, omega
        errors = np.empty((len(block), len(self.topics), 2))  # distance (m), angle (deg)
        times = np.zeros(len(block))
        for name, st_topic, so_topic in self.topics:
            st = [records[st_topic] for records in block]
            so = [records[so_topic] for records in block]
            state = np.array(
                [(m.tau_r, m.tau_l, m.u, m.omega, m.distance_error, m.angle_error_deg) for m in st],
                dtype=float,
            ).reshape(len(st), 6)
            column = self._column[name]
            positions[:, column] = [(m.x, m.y, m.u, m.omega) for m in st]
            errors[:, column] = state[:, 4:6]
            times = np.array([float(m.time) for m in st], dtype=float)
            self.summary.add(
                name,
                times,
                state,
                np.array([bool(m.converged) for m in so], dtype=bool),
                np.array([int(m.iterations) for m in so], dtype=np.int64),
                np.array([float(m.solve_time_ms) for m in so], dtype=float),
                [str(m.status) for m in so],
                [str(getattr(m, "policy", "")) for m in so],
            )
        self.summary.add_positions(
            times, positions[:, :, :2], positions[:, :, 2], positions[:, :, 3]
        )
        self.summary.add_errors(times, self._names, errors[:, :, 0], errors[:, :, 1])


def summarize_file(path: str | Path) -> dict:
    """:func:`summarize` of the log at ``path``, read in one pass with bounded memory.

    The same dict as ``summarize(read_log(path))`` (solve-time quantiles as stated there),
    without holding the log: memory does not grow with the number of steps. Records before
    the ``formcli.run`` metadata (never in formcli's own logs) are not summarised.

    Raises
    ------
    LogError
        As :func:`read_log`.
    """
    path = Path(path)
    stream = _StepStream()
    col = _Collected(metadata={}, attachments={}, topics={})
    tried = False

    def record(topic: str, step: int, message: Any) -> None:
        nonlocal tried
        if not tried and RUN_METADATA in col.metadata:
            tried = True
            with contextlib.suppress(LogError):  # raised again below, after the scan
                stream.start(_run_info(col, path))
        stream.record(topic, step, message)

    _scan(path, record, col)
    info = _run_info(col, path)
    if stream.summary is None:
        stream.start(info)
    stream.flush()
    assert stream.summary is not None
    result = _run_summary(col, path) if col.complete else None
    chunks = _chunk_problems(col, stream.summary.steps, stream.last, result)
    problems = col.problems + chunks + _dt_problem(info)
    return stream.summary.result(result, result is not None, problems, _torque_limits(col))


@dataclass(frozen=True)
class LoggedStep:
    """One step of a log with every robot's record: :class:`RobotLog`'s fields robot-first
    (R robots, in the run's order, ``names``) instead of step-first.

    Attributes
    ----------
    step : int
        The step number.
    time : float
        Simulation time (s).
    names : tuple of str
        The robots, as ``RunInfo.robots`` orders them.
    state, torque, reference : np.ndarray
        Shapes (R, 5), (R, 2), (R, 3), as in :class:`RobotLog`.
    distance, desired_distance, distance_error, angle_deg, desired_angle_deg,
    angle_error_deg, tracking_error, converged, iterations, residual, solve_time_ms : np.ndarray
        Shape (R,), as in :class:`RobotLog`.
    status, policy : list of str
        Length R.
    slack : np.ndarray
        Shape (R, 4), as in :class:`RobotLog`.
    """

    step: int
    time: float
    names: tuple[str, ...]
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
    slack: np.ndarray


def iter_steps(path: str | Path) -> Iterator[LoggedStep]:
    """The steps of the log at ``path`` one at a time, in order, each with every robot's
    record: the steps :func:`read_log` keeps (those logged for every robot), with the same
    numbers, read in one pass with memory that does not grow with the number of steps (the
    file stays open until the iteration ends). That holds for logs whose steps are each
    written once and in order, as formcli writes them: a step written again after it was
    complete, or completed after a later step, is left out here (as the streamed summary,
    :func:`summarize_file`, leaves it), while :func:`read_log` keeps a step's last records.

    Raises
    ------
    LogError
        As :func:`read_log` (when the iteration reaches the problem).
    """
    path = Path(path)
    col = _Collected(metadata={}, attachments={}, topics={})
    steps: _CompleteSteps | None = None
    for topic, step, message in _records_of(path, col):
        if steps is None:
            if RUN_METADATA not in col.metadata:
                continue  # (never in formcli's own logs: their records follow it)
            info = _run_info(col, path)
            steps = _CompleteSteps(info)
            names = tuple(r.name for r in info.robots)
        records = steps.add(topic, step, message)
        if records is None:
            continue
        states = [records[st] for _, st, _ in steps.topics]
        solves = [records[so] for _, _, so in steps.topics]
        st_rows, so_rows = _Rows(True, states[0]), _Rows(False, solves[0])
        for state, solve in zip(states, solves, strict=True):
            st_rows.add(step, state)
            so_rows.add(step, solve)
        count = len(states)
        fields = _fields_of(
            st_rows.values[:count], so_rows.values[:count], so_rows, list(range(count))
        )
        time = fields.pop("time")
        yield LoggedStep(step=step, time=float(time[0]), names=names, **fields)
    if steps is None:
        _run_info(col, path)  # (LogError: not a formcli run log)


__all__ = [
    "LogError",
    "LoggedStep",
    "RobotLog",
    "RunLog",
    "iter_steps",
    "log_path_problem",
    "read_log",
    "summarize",
    "summarize_file",
]
