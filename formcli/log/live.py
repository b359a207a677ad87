"""Live view: serve a run's topics over the Foxglove WebSocket protocol while it runs.

:class:`LiveServer` advertises exactly the channels of the run's MCAP log (same topics, same
protobuf schemas, same message bytes: both come from :class:`formcli.log.encoders.StepEncoder`)
through ``foxglove-sdk``'s WebSocket server (the Foxglove WebSocket protocol, subprotocol
``foxglove.sdk.v1``: see :data:`SUBPROTOCOLS`). Foxglove connects with *Open connection* ->
*Foxglove WebSocket* -> ``ws://127.0.0.1:8765``.

Message timestamps are simulation time (ns, as in the log), and the server advertises the
``time`` capability and broadcasts the simulation time after every step, so Foxglove's clock
follows the run. ``/scene/static`` (the robots' bodies and the reference path) is sent once
at start and again to every client that subscribes to it later.

Usage (the run loop)::

    with LiveServer(info, port=8765, speed=1.0) as live:  # speed=1.0: real time
        for record in loop.run(steps):
            writer.write_step(record)
            live.publish(record)
"""

from __future__ import annotations

import threading
import time
from types import TracebackType
from typing import Any

import foxglove
from foxglove.websocket import Capability

from formcli import __version__
from formcli.log.encoders import StepEncoder
from formcli.log.mcap import schema_data
from formcli.log.topics import STATIC_SCENE_TOPIC
from formcli.records import RunInfo, StepRecord

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
SUBPROTOCOLS = ("foxglove.sdk.v1",)
"""WebSocket subprotocols the server accepts: ``foxglove-sdk`` 0.30 speaks ``foxglove.sdk.v1``,
the Foxglove WebSocket protocol under its current name (same messages as
``foxglove.websocket.v1``, which it no longer accepts in the handshake)."""


class _Listener:
    """Sends the static scene again when a client subscribes to it.

    It is sent at once (from the server's thread) and once more with the next step, in case
    the subscription was not yet live when the callback ran; a repeat replaces, not adds.
    """

    def __init__(self, server: LiveServer) -> None:
        self._server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == STATIC_SCENE_TOPIC:
            self._server._send_static()
            self._server._static_wanted.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None


class LiveServer:
    """A Foxglove WebSocket server carrying one run's topics.

    Parameters
    ----------
    info : RunInfo
        The run; gives the channels (as in its MCAP log).
    host : str
        Interface to listen on; the default serves this machine only.
    port : int
        TCP port; 0 picks a free one (see :attr:`port`).
    speed : float, optional
        Pace :meth:`publish` so that simulation time runs ``speed`` times as fast as the wall
        clock (1.0: real time, so a viewer can follow the run); None (default) never waits.
    epoch_ns : int
        Epoch of the log times (ns), as the run's log (:mod:`formcli.log.epoch`).

    Notes
    -----
    The server starts in the constructor and stops on :meth:`close` (or leaving the ``with``
    block). :meth:`publish` never blocks on clients: the SDK queues messages per client and
    drops the oldest for a client that falls behind. Each server has its own
    ``foxglove.Context``, so several can run in one process.

    Raises
    ------
    RuntimeError
        The server cannot start (for example, the port is in use); from ``foxglove-sdk``.
    """

    def __init__(
        self,
        info: RunInfo,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        speed: float | None = None,
        epoch_ns: int = 0,
    ) -> None:
        if speed is not None and not speed > 0:
            raise ValueError(f"speed must be > 0 (got {speed!r})")
        self.info = info
        self.speed = speed
        self._clock: tuple[float, float] | None = None  # (wall s, simulation s) of step one
        self._host = host
        self._encoder = StepEncoder(info, epoch_ns)
        self._static_wanted = threading.Event()
        self._closed = False
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        for topic, message_class in self._encoder.channels():
            schema = foxglove.Schema(
                name=message_class.DESCRIPTOR.full_name,
                encoding="protobuf",
                data=schema_data(message_class),
            )
            self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="protobuf", context=self._context
            )
        self._server = foxglove.start_server(
            name=f"formcli {__version__}: {info.scenario_name} / {info.solver}",
            host=host,
            port=port,
            capabilities=[Capability.Time],
            server_listener=_Listener(self),
            supported_encodings=["protobuf"],
            context=self._context,
        )
        self._send_static()

    @property
    def port(self) -> int:
        """The TCP port the server listens on."""
        return int(self._server.port)

    @property
    def host(self) -> str:
        """The interface the server listens on."""
        return self._host

    @property
    def url(self) -> str:
        """``ws://HOST:PORT`` for Foxglove's *Foxglove WebSocket* connection."""
        return f"ws://{self._host}:{self.port}"

    def _send_static(self) -> None:
        self._static_wanted.clear()
        for topic, data in self._encoder.static_messages():
            self._channels[topic].log(data, log_time=self._encoder.epoch_ns)

    def publish(self, step: StepRecord) -> None:
        """Send every message of one control step (call it for every step, in order).

        Parameters
        ----------
        step : StepRecord
            Log time of its messages is ``epoch_ns + round(step.time * 1e9)`` ns.
        """
        if self._closed:
            raise RuntimeError("the live server is closed")
        if self._static_wanted.is_set():
            self._send_static()
        if self.speed is not None:
            self._wait(float(step.time))
        ns = self._encoder.log_time(step.time)
        for topic, data in self._encoder.encode(step):
            self._channels[topic].log(data, log_time=ns)
        self._server.broadcast_time(ns)

    def _wait(self, sim_time: float) -> None:
        now = time.monotonic()
        if self._clock is None:
            self._clock = (now, sim_time)
            return
        assert self.speed is not None
        due = self._clock[0] + (sim_time - self._clock[1]) / self.speed
        if due > now:
            time.sleep(due - now)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._server.stop()
        for channel in self._channels.values():
            channel.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._closed

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "SUBPROTOCOLS", "LiveServer"]
