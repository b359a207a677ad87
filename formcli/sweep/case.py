"""One case of a sweep, run where a Dask worker runs it: the closed loop and its figures.

:func:`run_case` is the task every worker runs. It closes the loop over the case's scenario
exactly as ``formcli run`` does (``ClosedLoop.step`` until the duration or an abort) and
keeps, while the run goes, the few numbers of a results row (:class:`CaseMetrics`): memory
does not grow with the steps, except for the solve times kept for their median and p99.
A case that aborts (exit 3 of ``formcli run``) or raises is a row with its status and
message; nothing escapes the task.

The figures are those ``formcli inspect`` reads from the log of ``formcli run`` on the same
scenario: the final errors are those of the last step logged (the failed step of an aborted
run), torques and solver statistics pool every robot of every step that a solver ran for.
"""

from __future__ import annotations

import math
import tempfile
import time
import traceback
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from formcli.errors import RunAborted
from formcli.log.writer import SKIPPED
from formcli.loop.closed_loop import ClosedLoop
from formcli.records import Obstacle, StepRecord
from formcli.safety import SafetyTracker, bodies
from formcli.scenario import Scenario
from formcli.verdict import VerdictTracker

LogPolicy = Literal["none", "failed", "all"]

#: Result columns a case produces (after ``case``, the varied paths and ``seed``).
METRIC_COLUMNS = (
    "status",
    "message",
    "formation_reached",
    "max_abs_final_distance_error_m",
    "max_abs_final_angle_error_deg",
    "settle_time_s",
    "max_abs_torque",
    "solve_time_ms_median",
    "solve_time_ms_p99",
    "not_converged",
    "wall_s",
    "safe",
    "collisions",
    "min_pair_distance_m",
    "min_obstacle_clearance_m",
    "limit_violations",
)
"""The last five are the safety verdict of the run (``formcli inspect --json``'s ``safety``:
``safe``, ``collisions``, ``min_pair_distance_m``, ``min_obstacle_clearance_m``, and
``limit_violations`` as one count, speed and turn-rate robot-steps together)."""


class CaseMetrics:
    """The figures of one run, fed one step record at a time.

    Parameters
    ----------
    scenario : Scenario
        The case's scenario (its followers and formation tolerance).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.followers = [f.name for f in scenario.formation.followers]
        self.tracker = VerdictTracker(self.followers, scenario.formation.tolerance.to_tolerance())
        self.last: StepRecord | None = None
        self.max_abs_torque = -math.inf
        self.solve_times_ms: list[float] = []
        self.not_converged = 0
        self.safety = SafetyTracker(
            bodies(scenario), [Obstacle.from_json(o.model_dump()) for o in scenario.obstacles]
        )

    def add(self, record: StepRecord) -> None:
        """Take one step's record (every robot)."""
        self.last = record
        self.tracker.add_step(record)
        states = {robot.name: robot.state for robot in record.robots}
        self.safety.add_step(record.time, np.array([states[n] for n in self.safety.names]))
        for robot in record.robots:
            torque = float(np.max(np.abs(robot.torque)))
            if torque > self.max_abs_torque:
                self.max_abs_torque = torque
            if robot.solve.status != SKIPPED:
                self.solve_times_ms.append(robot.solve.solve_time * 1e3)
                self.not_converged += robot.solve.solver_failed

    def row(self, status: str = "completed") -> dict[str, Any]:
        """The metric columns of the results row (None where the run gives no value) of a run
        of ``status`` (the formation is not reached in a run that did not complete)."""
        followers = set(self.followers)
        last = self.last
        finals = [] if last is None else [r for r in last.robots if r.name in followers]
        # at the last step recorded, as `formcli run` judges
        verdict = self.tracker.verdict(status=status)
        settled = [v.settled_at_s for v in verdict.robots.values()]
        times = np.asarray(self.solve_times_ms)
        safety = self.safety.verdict()
        return {
            "formation_reached": None if last is None else bool(verdict.reached),
            "max_abs_final_distance_error_m": _max([abs(r.distance_error) for r in finals]),
            "max_abs_final_angle_error_deg": _max(
                [abs(math.degrees(r.angle_error)) for r in finals]
            ),
            "settle_time_s": None
            if not settled or any(s is None for s in settled)
            else float(max(settled)),
            "max_abs_torque": None if last is None else self.max_abs_torque,
            "solve_time_ms_median": float(np.median(times)) if times.size else None,
            "solve_time_ms_p99": float(np.percentile(times, 99)) if times.size else None,
            "not_converged": self.not_converged,
            "safe": None if last is None else bool(safety.safe),
            "collisions": None if last is None else int(safety.collisions),
            "min_pair_distance_m": safety.min_pair_distance_m,
            "min_obstacle_clearance_m": safety.min_obstacle_clearance_m,
            "limit_violations": None
            if last is None
            else int(sum(safety.limit_violations.values())),
        }


def _max(values: list[float]) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return max(finite) if finite else None


def run_case(index: int, scenario: Mapping | str, logs: LogPolicy = "none") -> dict[str, Any]:
    """Run one case; the Dask task.

    Parameters
    ----------
    index : int
        Case number (names its log).
    scenario : mapping or str
        The case's scenario as raw data (what a sweep sends: quicker to ship than YAML) or
        as YAML text; a valid scenario (the sweep validated it). Its log, when kept,
        attaches it as YAML.
    logs : {"none", "failed", "all"}
        Which runs return their MCAP log: ``failed`` runs a case that did not complete
        again, with the log (a run is deterministic, so it is the same run).

    Returns
    -------
    dict
        :data:`METRIC_COLUMNS` and ``log``: the MCAP file's bytes, or None.
    """
    start = time.perf_counter()
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS}
    log: bytes | None = None
    try:
        data = yaml.safe_load(scenario) if isinstance(scenario, str) else scenario
        model = Scenario.model_validate(data)
        text = scenario if isinstance(scenario, str) else None
        status, message, metrics = _run(model, data, text, index, logs == "all")
        row.update(metrics.row(status))
        log = metrics.log
        if status != "completed" and logs == "failed":
            log = _run(model, data, text, index, True)[2].log
    except Exception as exc:  # the sweep goes on: the row says what happened
        status = "error"
        message = f"{type(exc).__name__}: {exc}"
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        if last:
            message += f" (at {Path(last[0].filename).name}:{last[0].lineno})"
    row.update(status=status, message=message, wall_s=time.perf_counter() - start)
    row["log"] = log
    return row


def run_cases(
    indices: list[int], scenarios: list[Mapping | str], logs: LogPolicy = "none"
) -> list[dict[str, Any]]:
    """Run several cases one after another; the Dask task of a chunk of cases.

    A task costs the client, the scheduler and the worker a few milliseconds whatever it
    does, as much as a whole short case: a chunk of cases shares that cost. Each case is
    :func:`run_case` (its own ``wall_s``, an exception in one is that case's row).

    Returns
    -------
    list of dict
        One :func:`run_case` result per index, in order.
    """
    return [run_case(i, s, logs) for i, s in zip(indices, scenarios, strict=True)]


class _Metrics(CaseMetrics):
    log: bytes | None = None


def _run(
    scenario: Scenario, data: Any, text: str | None, index: int, with_log: bool
) -> tuple[str, str, _Metrics]:
    """Close the loop over ``scenario`` as ``formcli run`` does; ``(status, message,
    metrics)``, the metrics holding the log's bytes when ``with_log`` (recorded as
    ``formcli run`` records, attaching ``text``, or ``data`` as YAML)."""
    loop = ClosedLoop(scenario)
    metrics = _Metrics(scenario)
    total = scenario.simulation.steps
    status, message = "completed", ""
    with tempfile.TemporaryDirectory(prefix="formcli-case-") as tmp:
        recorder = None
        if with_log:
            text = dump_yaml(data) if text is None else text
            recorder = _recorder(scenario, text, index, loop, total, Path(tmp))
        try:
            for _ in range(total):
                record = loop.step()
                metrics.add(record)
                if recorder is not None:
                    recorder.record(record)
        except RunAborted as exc:
            if exc.record is not None:
                metrics.add(exc.record)
            if recorder is not None:
                recorder.aborted(exc)
            status, message = "aborted", str(exc)
        if recorder is not None:
            recorder.close(status, message)
            metrics.log = recorder.writer.path.read_bytes()
    return status, message, metrics


def dump_yaml(data: Any) -> str:
    """``data`` as YAML text, keys in their order (libyaml's dumper when available)."""
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(data, Dumper=dumper, sort_keys=False, allow_unicode=True)


def _recorder(scenario: Scenario, text: str, index: int, loop: ClosedLoop, total: int, tmp: Path):
    from formcli.log.recording import RunRecorder
    from formcli.log.run_info import run_info
    from formcli.log.writer import RunLogWriter

    name = f"case-{index:04d}"
    info = run_info(scenario, text, Path(f"{name}.yaml"), loop, total)
    return RunRecorder(loop, RunLogWriter(tmp / f"{name}.mcap", info))


def probe() -> str:
    """What a worker answers before cases are sent to it: formcli's version (the import of
    this module proves that the worker has formcli and its dependencies)."""
    from formcli import __version__

    return __version__


def warm_up() -> float:
    """Load the SDN's compiled kernels in this process (numba's cache, or a compile), so
    that no case's ``wall_s`` pays for them; returns the seconds it took."""
    from formcli.solvers.registry import get_solver, probe_qp

    start = time.perf_counter()
    get_solver("sdn").solve(probe_qp())
    return time.perf_counter() - start
