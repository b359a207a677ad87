"""Write one run to one MCAP file, step by step, while the run goes: the file's life cycle.

Topics (log and publish times are simulation time in integer nanoseconds):

- ``/robots/<name>/state`` ``formcli.RobotStep``, one per robot and step;
- ``/robots/<name>/solver`` ``formcli.SolverStep``, one per robot and step;
- ``/tf`` ``foxglove.FrameTransforms``, one per step: transform ``world`` -> ``<name>`` for
  every robot (translation ``(x, y, 0)``, rotation ``psi`` about z);
- ``/scene`` ``foxglove.SceneUpdate``, one per step, the moving part of the 3D scene;
- ``/scene/trails`` ``foxglove.SceneUpdate``, one message every ``TRAIL_PERIOD`` (0.25 s,
  rounded to whole steps; the first at step 0);
- ``/scene/static`` ``foxglove.SceneUpdate``, one message at log time 0: the robots' bodies
  (frame-locked to their frames) and the root leader's reference path;
- ``/events`` ``foxglove.Log``, solver events, only when they happen.

Each topic family has its encoder in :mod:`formcli.log.encoders` (``records``, ``transforms``,
``scene``, ``events``, ``metadata``; the scene's entities and the events are described
there); this module owns the file: where it is written, when it is published, what is kept.

Metadata records: ``formcli.run`` and ``formcli.versions`` at open, ``formcli.result`` at close;
attachment ``scenario.yaml`` holds the scenario text. See :mod:`formcli.log.schema` for fields.

The file is written to ``.<name>.partial`` beside the target and renamed to the target on
:meth:`RunLogWriter.close`, so a finished log appears atomically; chunks are small (64 KiB) and
flushed as they complete, so a killed run leaves a readable partial file that loses little.

Cost: :class:`StepEncoder` reads a step's records into arrays once, packs every robot's
records from them at once, builds the scene and ``/tf`` messages once and afterwards only
sets the fields that change (fixed geometry, colours and the reference path are never
rebuilt), and the MCAP records of a step are packed in one pass
(:class:`formcli.log.mcap.FastWriter`); docs/FLEETS.md has the costs at 100 to 10,000 robots.
For the paper's run, before those changes: on the 2-core
development machine a step of the paper's three robots costs about 0.085 ms to encode and
0.045 ms to write (0.13 ms, 52 ms for the 400-step run; opening and closing the file add
about 9 ms): one encoder per topic family costs about 20 % more than the single encoder it
replaced (measured in one process against it). The encoded step is about 2.8 kB before
compression (the static scene, once, 8 kB).
"""

from __future__ import annotations

import _signal
import contextlib
import json
import os
import signal
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType

from formcli import __version__
from formcli.log.encoders import (
    BODY_SIZE,
    LIMIT_TOLERANCE,
    LINK_ERROR_SCALE,
    PATH_POINTS,
    TRAIL_PERIOD,
    TRAIL_POINTS,
    StepEncoder,
    link_color,
    run_metadata,
    torque_limits,
)
from formcli.log.files import (
    OutputPathError,
    check_name,
    check_target,
    create_partial,
    partial_path,
    publish,
)
from formcli.log.mcap import FastWriter, schema_data
from formcli.log.topics import (
    EVENTS_TOPIC,
    RESULT_METADATA,
    RUN_METADATA,
    SCENARIO_ATTACHMENT,
    SCENE_TOPIC,
    SKIPPED,
    STATIC_SCENE_TOPIC,
    TF_TOPIC,
    TRAILS_TOPIC,
    VERSIONS_METADATA,
    WORLD_FRAME,
    sim_ns,
    solver_topic,
    state_topic,
)
from formcli.records import RunInfo, RunSummary, StepRecord

CHUNK_SIZE = 64 * 1024
"""Uncompressed chunk size (bytes) after which a chunk is compressed and written."""


LOG_WRITE_FAILED = 5
"""Exit code of a command whose log could not be written (disk full, file-size limit, I/O)."""


class LogWriteError(OSError):
    """The log file could not be written (disk full, file-size limit, I/O error).

    ``str()`` says what failed and what was kept; ``kept`` is the partial file left with the
    steps written before the failure, or None when nothing was kept.
    """

    def __init__(self, message: str, kept: Path | None) -> None:
        super().__init__(message)
        self.kept = kept


_writing = 0  # sections of log writing now running (see writing())


def writing() -> bool:
    """Whether a log is being written now (a step or the finalisation).

    A signal handler that raises (``KeyboardInterrupt``) should not while this is true: a
    signal the system delivered just before :func:`signals_held` blocked it still runs its
    Python handler inside the section. ``formcli run``'s handler then defers the stop to
    the end of the step.
    """
    return _writing > 0


class signals_held:  # noqa: N801 - used as a function: ``with signals_held():``
    """Hold SIGINT and SIGTERM back while the block runs (they are delivered after it).

    A step or the finalisation is then written whole or not at all: a signal's
    ``KeyboardInterrupt`` comes between two of them. Under Python's default SIGINT handler
    the signals are masked (a signal that came just before the mask may still fire inside);
    under another handler, that handler is expected to check :func:`writing` (as
    ``formcli run``'s does) and nothing is masked. A class, not a generator: it runs at
    every step.
    """

    __slots__ = ("_previous",)

    def __enter__(self) -> None:
        global _writing
        _writing += 1
        # Python's own SIGINT handler raises anywhere: block it. A handler that checks
        # writing() (formcli run's) needs no mask, which saves two system calls a step.
        cooperative = _getsignal(_SIGINT) is not signal.default_int_handler
        self._previous = None if cooperative or not _MASK else _block()

    def __exit__(self, *exc: object) -> None:
        global _writing
        try:
            if self._previous is not None:
                _signal.pthread_sigmask(signal.SIG_SETMASK, self._previous)
        finally:
            _writing -= 1


def _block() -> Any:
    return _signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)


# (signal's own getsignal and pthread_sigmask wrap the C functions of _signal and turn what
# they return into enums: getsignal by raising and catching a ValueError for a handler that
# is a function: 3.9 of the 5.5 us that holding the signals cost a step)
_getsignal = _signal.getsignal
_SIGINT = int(signal.SIGINT)
_MASK = hasattr(_signal, "pthread_sigmask")
_HELD = {int(signal.SIGINT), int(signal.SIGTERM)}


class RunLogWriter:
    """Write one run to one MCAP file.

    Parameters
    ----------
    path : Path
        Target file. While running, data goes to ``.<name>.partial`` in the same directory
        (created exclusively, never through a link, and locked: :mod:`formcli.log.files`);
        :meth:`close` renames it to ``path``. The parent directory is created if missing.
    info : RunInfo
        What is known before the first step; written as metadata and attachment at once.
    force : bool
        Replace an existing ``path`` and a partial file left by an ended run. Without it an
        existing ``path`` or partial file raises ``FileExistsError``
        (:class:`formcli.log.files.OutputExists`) before anything is written. A partial file
        another run is writing raises :class:`formcli.log.files.OutputBusy` either way.
    fast : bool
        Use the cheaper message writer (the default; same bytes as mcap's own, which
        ``fast=False`` uses).
    epoch_ns : int
        The log's epoch (ns since 1970-01-01 UTC): log time = epoch + scenario time. The
        commands pass the run's start (:func:`formcli.log.epoch.run_epoch_ns`); the default
        0 makes log times the scenario time.

    Notes
    -----
    Used as a context manager, an exception inside the ``with`` block closes the log with
    status ``"aborted"`` (``"interrupted"`` for ``KeyboardInterrupt``) and still publishes it;
    leaving the block normally without :meth:`close` closes it as ``"completed"``. The step
    count is then the number of steps written.

    A write that fails (disk full ...) raises :class:`LogWriteError`: the partial file is kept
    when at least one step was written before (it is readable up to its last whole chunk),
    removed otherwise; the writer is then closed. SIGINT and SIGTERM are held back while a
    step or the finalisation is written (:func:`signals_held`).
    """

    def __init__(
        self,
        path: Path,
        info: RunInfo,
        force: bool = False,
        fast: bool = True,
        epoch_ns: int = 0,
    ) -> None:
        self.path = Path(path)
        check_name(self.path)
        check_target(self.path, force)
        self.force = force
        self.partial_path = partial_path(self.path)
        self.info = info
        self.steps_written = 0
        self.published: Path | None = None
        self._closed = False
        self._event_sequence = 0
        self._encoder = StepEncoder(info, epoch_ns)
        self.epoch_ns = self._encoder.epoch_ns
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, _ = create_partial(self.path, force)
        self._file: IO[bytes] = os.fdopen(fd, "wb")
        try:
            self._writer = FastWriter(
                self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD
            )
            self._writer.start(profile="", library=f"{LIBRARY_IDENTIFIER} formcli/{__version__}")
            self._writer._fast &= fast
            limits = self._encoder.torque_limits
            self._writer.add_metadata(RUN_METADATA, run_metadata(info, limits, self.epoch_ns))
            self._writer.add_metadata(
                VERSIONS_METADATA, {str(k): str(v) for k, v in info.versions.items()}
            )
            self._writer.add_attachment(
                create_time=self.epoch_ns,
                log_time=self.epoch_ns,
                name=SCENARIO_ATTACHMENT,
                media_type="application/yaml",
                data=info.scenario_text.encode("utf-8"),
            )
            self._channels = self._register_channels()
            static = [(self._channels[t], 0, data) for t, data in self._encoder.static_messages()]
            self._writer.add_messages(static, self.epoch_ns)
            self._file.flush()
        except OSError as exc:
            raise self._failed(exc, "start") from None
        except BaseException:
            self._closed = True
            with contextlib.suppress(OSError):
                self._file.close()
            self.partial_path.unlink(missing_ok=True)
            raise

    def _failed(self, exc: OSError, doing: str) -> LogWriteError:
        """Close after a failed write; keep the partial file if it holds steps."""
        self._closed = True
        with contextlib.suppress(OSError, ValueError):
            self._file.close()
        reason = exc.strerror or str(exc)
        if self.steps_written:
            kept: Path | None = self.partial_path
            what = (
                f"the unfinished log {self.partial_path} is kept with the steps that reached "
                f"the disk (of {self.steps_written} written; `formcli inspect` reads it)"
            )
        else:
            kept = None
            self.partial_path.unlink(missing_ok=True)
            what = "nothing was kept"
        return LogWriteError(f"cannot {doing} the log {self.path}: {reason}; {what}", kept)

    def _register_channels(self) -> dict[str, int]:
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        pending: list[tuple[str, str, int]] = []  # channels not registered yet, in order

        def register_pending() -> None:
            ids = self._writer.register_channels(pending)
            channels.update((topic, i) for (topic, _, _), i in zip(pending, ids, strict=True))
            pending.clear()

        for topic, message_class in self._encoder.channels():
            name = message_class.DESCRIPTOR.full_name
            if name not in schema_ids:  # each schema just before its first channel
                register_pending()
                schema_ids[name] = self._writer.register_schema(
                    name=name, encoding=SchemaEncoding.Protobuf, data=schema_data(message_class)
                )
            pending.append((topic, MessageEncoding.Protobuf, schema_ids[name]))
        register_pending()
        return channels

    def write_step(self, step: StepRecord) -> None:
        """Append every robot's records of one control step.

        Parameters
        ----------
        step : StepRecord
            Log time of all its messages is ``epoch_ns + round(step.time * 1e9)`` ns.

        Raises
        ------
        KeyError
            A robot of the step is not in the run info (nothing of the step is written).
        LogWriteError
            The file could not be written; the writer is closed.
        """
        if self._closed:
            raise RuntimeError(f"run log {self.path} is closed")
        ns = self._encoder.log_time(step.time)
        seq = int(step.index)
        channels = self._channels
        messages = []
        for topic, data in self._encoder.encode(step):
            if topic == EVENTS_TOPIC:
                self._event_sequence += 1
                messages.append((channels[topic], self._event_sequence, data))
            else:
                messages.append((channels[topic], seq, data))
        with signals_held():
            try:
                self._writer.add_messages(messages, ns)
                # Completed chunks go to the OS at once, so a killed run loses at most one chunk.
                self._file.flush()
            except OSError as exc:
                raise self._failed(exc, "write") from None
            self.steps_written += 1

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

        Raises
        ------
        LogWriteError
            The file could not be finished (disk full ...); see the class notes.
        formcli.log.files.OutputExists
            Without ``force``, the target was created by someone else while the run went;
            the finished log stays as the partial file.
        """
        if self._closed:
            raise RuntimeError(f"run log {self.path} is already closed")
        with signals_held():
            self._closed = True
            result = {
                "status": str(summary.status),
                "steps": str(int(summary.steps)),
                "message": str(summary.message),
            }
            if summary.extra:
                result["extra"] = json.dumps(summary.extra, sort_keys=True, default=str)
            try:
                self._writer.add_metadata(RESULT_METADATA, result)
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
                publish(self._file.fileno(), self.partial_path, self.path, self.force)
            except OutputPathError:
                self._file.close()
                raise
            except OSError as exc:
                raise self._failed(exc, "finish") from None
            self._file.close()  # after publishing: the lock is held until then
            self.published = self.path
        return self.path

    def discard(self) -> None:
        """Abandon an open log: close it and remove its partial file (nothing is published).

        For a run stopped before its first step, which leaves no log.
        """
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError, ValueError):
            self._file.close()
        self.partial_path.unlink(missing_ok=True)

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` or :meth:`discard` has been called (or a write failed)."""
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
        elif isinstance(exc, (KeyboardInterrupt, SystemExit)):  # Ctrl-C, a signal's exit
            status, message = "interrupted", "interrupted by the user"
        else:
            status, message = "aborted", f"{type(exc).__name__}: {exc}"
        self.close(RunSummary(status=status, steps=self.steps_written, message=message))


__all__ = [
    "BODY_SIZE",
    "CHUNK_SIZE",
    "LOG_WRITE_FAILED",
    "LogWriteError",
    "EVENTS_TOPIC",
    "LIMIT_TOLERANCE",
    "LINK_ERROR_SCALE",
    "PATH_POINTS",
    "RESULT_METADATA",
    "RUN_METADATA",
    "SCENARIO_ATTACHMENT",
    "SCENE_TOPIC",
    "SKIPPED",
    "STATIC_SCENE_TOPIC",
    "TF_TOPIC",
    "TRAILS_TOPIC",
    "TRAIL_PERIOD",
    "TRAIL_POINTS",
    "VERSIONS_METADATA",
    "WORLD_FRAME",
    "RunLogWriter",
    "StepEncoder",
    "link_color",
    "partial_path",
    "run_metadata",
    "schema_data",
    "signals_held",
    "writing",
    "sim_ns",
    "solver_topic",
    "state_topic",
    "torque_limits",
]
