"""Run a sweep's cases on Dask distributed and stream their rows to the results file.

The client submits the cases in chunks (:func:`chunk_size`: a task costs a few milliseconds of
client, scheduler and worker time, as much as a whole short case, so a chunk shares it), at
most a window of chunks at a time (a few per worker thread), takes each chunk's rows as they
come, writes them (:class:`results.ResultsWriter`) with the logs that are kept, and submits
the next: the client's memory is bounded by the window and one row group, whatever the
number of cases. Workers are a local cluster of worker processes (one thread
each) or those of an existing scheduler (``--scheduler tcp://HOST:PORT``), which must have
formcli installed: a task names ``formcli.sweep.case.run_cases``, it does not carry code.

A task that fails on the cluster (a worker that died running it) is a row of status
``error``; a signal (Ctrl-C, SIGTERM) stops submitting, cancels what is running and keeps
every finished row.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import signal
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from formcli.errors import UserError
from formcli.sweep import case as case_module
from formcli.sweep import log_path, worker_signals
from formcli.sweep.results import ResultsWriter, make_row, schema
from formcli.sweep.spec import Sweep
from formcli.terminal.console import progress_bar
from formcli.terminal.warmup import usable_cores

WORKER_WAIT_S = 60.0
"""How long to wait for a first worker of an external scheduler."""

SCHEDULER_ANSWER_S = 20.0
"""How long an external scheduler has to accept the connection and answer who it is (s); a
port that accepts and never answers is an error after this time, not a hang."""

SCHEDULER_PROTOCOLS = ("tcp",)
"""The address schemes ``--scheduler`` takes (``HOST:PORT`` is ``tcp://HOST:PORT``).
``tls://`` needs certificates and ``ucx://`` a UCX installation that a sweep's command line
cannot configure; ``inproc://`` is another process's memory."""

LOCAL_WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.worker.multiprocessing-method": "forkserver",
}
"""Dask settings of the local cluster's workers (a remote cluster keeps its own)."""

MAX_CHUNK = 8
"""Most cases in one task."""

CHUNKS_PER_THREAD = 8
"""Chunks per worker thread that a sweep is cut into at least, so that the last ones balance
the load (a chunk is at most :data:`MAX_CHUNK` cases)."""


def chunk_size(cases: int, threads: int) -> int:
    """Cases per task for ``cases`` cases on ``threads`` worker threads (1 to MAX_CHUNK)."""
    return max(1, min(MAX_CHUNK, cases // max(1, CHUNKS_PER_THREAD * threads)))


@dataclass
class SweepOutcome:
    """What a run of the sweep did.

    Attributes
    ----------
    ran : int
        Cases run now.
    unkept_logs : list of str
        Why a case's log was not kept (a link at its name ...), one line per case.
    skipped : int
        Cases already in the results (``--resume``).
    statuses : Counter
        Status -> cases run now.
    interrupted : bool
        A signal stopped the sweep before every case ran.
    elapsed_s : float
        Wall time from the first submission to the last row.
    workers : int
        Worker threads of the cluster.
    """

    ran: int = 0
    unkept_logs: list[str] = field(default_factory=list)
    skipped: int = 0
    statuses: Counter = field(default_factory=Counter)
    interrupted: bool = False
    elapsed_s: float = 0.0
    workers: int = 0


@contextlib.contextmanager
def connect(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client of ``scheduler``, or of a new local cluster of ``workers`` processes of
    one thread each (the number of cores by default), closed on exit. Every worker has loaded
    the solver's compiled kernels (a worker that joins later loads them in its first case).

    Raises
    ------
    UserError
        The scheduler cannot be reached, has no worker, or its workers lack formcli.
    """
    import dask
    from distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            # The workers' statistical profiler samples the running case's stack every 10 ms:
            # CPU time the case does not get (the nanny passes this config to its worker).
            stack.enter_context(dask.config.set(LOCAL_WORKER_CONFIG))
            start_fork_server()
            cluster = LocalCluster(
                n_workers=workers or usable_cores(),
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                # a worker's failure is its cases' rows; its log lines (a heartbeat to a
                # scheduler that is stopping after a Ctrl-C) are no message for the user
                silence_logs=logging.CRITICAL,
            )
            stack.enter_context(cluster)
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(_remote(scheduler))
        client.run(case_module.warm_up)
        yield client


def start_fork_server() -> None:
    """Start multiprocessing's fork server for the local cluster's workers so that they ignore
    SIGINT: a terminal's Ctrl-C reaches the whole process group, and the client, not each
    worker, decides what a Ctrl-C stops.

    The server imports :mod:`formcli.sweep.worker_signals` first, which ignores SIGINT there
    (the disposition every worker it forks gets, a restart's too). It is started with SIGINT
    blocked in this thread, which the server inherits until that module unblocks it; this
    process's own disposition never changes, so a Ctrl-C now reaches the sweep's handler
    (ignoring it here for the server's start lost a Ctrl-C in those milliseconds: the sweep ran
    to its end and exited 0). The resource tracker is started before, because its start
    unblocks SIGINT in the calling thread. A server already running is left as it is."""
    import multiprocessing.forkserver
    import multiprocessing.resource_tracker

    from distributed.utils import get_mp_context

    context = get_mp_context()  # (sets Dask's preload list: distributed and its packages)
    preload = getattr(multiprocessing.forkserver._forkserver, "_preload_modules", [])
    first = worker_signals.__name__
    context.set_forkserver_preload([first, *(name for name in preload if name != first)])
    multiprocessing.resource_tracker.ensure_running()
    blocked = hasattr(signal, "pthread_sigmask")
    if blocked:
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def check_scheduler_address(scheduler: str) -> str:
    """``scheduler`` as a ``tcp://HOST:PORT`` address.

    Raises
    ------
    UserError
        Another protocol (named in the message), or no host and port.
    """
    scheme, sep, rest = scheduler.partition("://")
    if not sep:
        scheme, rest = "tcp", scheduler
    if scheme.lower() not in SCHEDULER_PROTOCOLS:
        raise UserError(
            f"--scheduler {scheduler}: the protocol {scheme}:// is not supported; give the "
            "scheduler's tcp://HOST:PORT address (`dask scheduler` prints it)"
        )
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UserError(
            f"--scheduler {scheduler}: expected tcp://HOST:PORT with a port from 1 to 65535"
        )
    return f"tcp://{rest}"


def _identify(address: str) -> None:
    """Ask the process at ``address`` who it is, within :data:`SCHEDULER_ANSWER_S` in all; a
    ``distributed.Client`` would wait forever for a port that accepts and never answers, and
    a server of another protocol (HTTP) can answer bytes that it reads as a frame of EiB.

    Raises
    ------
    UserError
        No answer within the time, no connection, or an answer that is not a Dask
        scheduler's.
    """
    import asyncio

    from distributed.comm import connect

    timeout_s = SCHEDULER_ANSWER_S

    async def identity() -> Any:
        # refused connections are retried until this timeout: before the whole wait's end,
        # so that a port nothing listens on reads as "cannot connect"
        comm = await connect(address, timeout=0.75 * timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        answer = asyncio.run(asyncio.wait_for(identity(), timeout_s))
    except (TimeoutError, asyncio.TimeoutError):
        raise UserError(
            f"--scheduler {address}: no answer within {timeout_s:g} s; is a Dask "
            "scheduler listening there (`dask scheduler` prints its tcp://HOST:PORT)?"
        ) from None
    except OSError as exc:
        raise UserError(
            f"--scheduler {address}: cannot connect ({exc}); start it with `dask scheduler` "
            "and give its tcp://HOST:PORT address"
        ) from None
    except Exception as exc:  # (MemoryError too) another protocol's bytes read as frames
        answer = exc
    if not (isinstance(answer, dict) and answer.get("type") == "Scheduler"):
        raise UserError(
            f"--scheduler {address}: the server there is not a Dask scheduler (it answered "
            "something else); give the address `dask scheduler` prints"
        )


def _remote(scheduler: str) -> Any:
    """A client of an existing scheduler with at least one worker that can run cases."""
    from distributed import Client

    address = check_scheduler_address(scheduler)
    _identify(address)
    try:
        client = Client(address, timeout=f"{SCHEDULER_ANSWER_S:g}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise UserError(
            f"--scheduler {scheduler}: cannot connect ({exc}); start it with `dask scheduler` "
            "and give its tcp://HOST:PORT address"
        ) from None
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except TimeoutError:
        client.close()
        raise UserError(
            f"--scheduler {scheduler}: no worker joined within {WORKER_WAIT_S:g} s; start "
            f"workers with `dask worker {scheduler}` where formcli is installed"
        ) from None
    try:
        client.submit(case_module.probe, pure=False).result(timeout=WORKER_WAIT_S)
    except Exception as exc:
        client.close()
        raise UserError(
            f"--scheduler {scheduler}: a worker cannot run formcli cases ({type(exc).__name__}: "
            f"{exc}); install formcli (the same version) where the workers run"
        ) from None
    return client


def run_sweep(
    client: Any,
    sweep: Sweep,
    directory: Path,
    todo: list[int],
    *,
    resume: bool = False,
    logs: case_module.LogPolicy = "none",
    stopped: Callable[[], bool] = lambda: False,
) -> SweepOutcome:
    """Run the cases ``todo`` (indices) of ``sweep`` on ``client``'s cluster, writing
    ``DIR/results.parquet``.

    Parameters
    ----------
    client : distributed.Client
        As :func:`connect` gives it.
    resume : bool
        Keep the rows already in ``DIR/results.parquet``.
    stopped : callable
        Polled twice a second; True stops the sweep (finished rows are kept).
    """
    from distributed import wait

    outcome = SweepOutcome(skipped=len(sweep.cases) - len(todo))
    kinds = schema(sweep)
    writer = ResultsWriter(directory, kinds, keep_previous=resume)
    start = time.perf_counter()
    pending: dict[Any, int] = {}
    # keys unique to this run: another client's sweep on the same scheduler has its own
    run_id = f"formcli-sweep-{uuid.uuid4().hex[:12]}"
    queue = iter(todo)
    try:
        outcome.workers = sum(client.nthreads().values())
        window = max(4, 4 * outcome.workers)
        failed = 0
        with progress_bar() as progress:
            task = progress.add_task(f"sweep: {failed} failed", total=len(todo))

            size = chunk_size(len(todo), outcome.workers)

            def submit() -> None:
                while len(pending) < window:
                    chunk = list(itertools.islice(queue, size))
                    if not chunk:
                        return
                    data = [sweep.case_data(sweep.cases[index]) for index in chunk]
                    future = client.submit(
                        case_module.run_cases,
                        chunk,
                        data,
                        logs,
                        key=f"{run_id}-cases-{chunk[0]}-{chunk[-1]}",
                    )
                    pending[future] = chunk

            submit()
            while pending:
                if stopped():
                    outcome.interrupted = True
                    break
                try:
                    done = wait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED").done
                except TimeoutError:
                    continue
                for future in done:
                    chunk = pending.pop(future)
                    if future.status != "finished" and stopped():
                        continue  # lost while stopping: not rows, --resume runs them
                    for index, result in zip(chunk, _results(future, len(chunk)), strict=True):
                        log = result.pop("log", None)
                        if log is not None:
                            _keep_log(directory, index, log, outcome)
                        writer.add(make_row(sweep, index, result, kinds))
                        outcome.ran += 1
                        outcome.statuses[result["status"]] += 1
                        if result["status"] != "completed":
                            failed += 1
                    progress.update(task, advance=len(chunk), description=f"sweep: {failed} failed")
                if not stopped():
                    submit()
            if pending:
                outcome.interrupted = True
    finally:
        outcome.elapsed_s = time.perf_counter() - start
        for future in pending:
            future.cancel()
        writer.close()
    return outcome


def _keep_log(directory: Path, index: int, log: bytes, outcome: SweepOutcome) -> None:
    """Write case ``index``'s log to ``DIR/logs`` under the rules of every output (never
    through a link; a log of an earlier, unfinished sweep of the same DIR is replaced); a
    log that cannot be written is said in ``outcome``, the sweep goes on."""
    from formcli.log.files import OutputPathError, output_dir, write_output

    path = log_path(directory, index)
    try:
        output_dir(path.parent, "--out", "logs")
        write_output(path, log, True, "--logs", "case log")
    except OSError as exc:  # OutputPathError (a link ...), a full disk
        reason = str(exc) if isinstance(exc, OutputPathError) else f"{path}: {exc}"
        outcome.unkept_logs.append(f"case {index}: its log was not kept: {reason}")


def _results(future: Any, cases: int) -> list[dict[str, Any]]:
    """The chunk's rows; a task the cluster failed to run gives each of its ``cases`` a row
    of status ``error``."""
    if future.status == "finished":
        return future.result()
    try:
        exc = future.exception()
        message = f"the cluster could not run this case ({type(exc).__name__}: {exc})"
    except Exception as err:  # cancelled
        message = f"the cluster could not run this case ({type(err).__name__})"
    row = {c: None for c in case_module.METRIC_COLUMNS}
    row.update(status="error", message=message)
    return [dict(row) for _ in range(cases)]
