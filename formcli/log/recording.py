"""Recording a closed loop into its log: every step written and judged, the log finalised
with the loop's counts, the formation verdict and the safety verdict. ``formcli run`` and
``formcli.api.run`` record through this one class, so their logs say the same things."""

from __future__ import annotations

import numpy as np

from formcli.errors import RunAborted
from formcli.log.writer import RunLogWriter
from formcli.loop.closed_loop import ClosedLoop
from formcli.records import RunSummary, StepRecord
from formcli.safety import SafetyTracker, bodies
from formcli.verdict import PhaseTracker, VerdictTracker


class RunRecorder:
    """Writes the steps of ``loop`` to ``writer`` and judges the formation as they come.

    Parameters
    ----------
    loop : ClosedLoop
    writer : RunLogWriter
        An open log; :meth:`close` finalises it.
    """

    def __init__(self, loop: ClosedLoop, writer: RunLogWriter) -> None:
        self.loop = loop
        self.writer = writer
        formation = loop.scenario.formation
        followers = [f.name for f in formation.followers]
        self.verdict = VerdictTracker(followers, formation.tolerance.to_tolerance())
        # (a run whose formation never changes has one phase, judged by ``verdict``)
        self.phases = (
            PhaseTracker(followers, formation.tolerance.to_tolerance())
            if loop.schedule.changes_formation
            else None
        )
        self.safety = SafetyTracker(bodies(writer.info), writer.info.obstacles)
        # (the last fleet names, where each of the tracker's robots is in them, or None)
        self._order: tuple[tuple[str, ...], np.ndarray | slice | None] | None = None

    @property
    def steps_written(self) -> int:
        """Steps in the log so far."""
        return self.writer.steps_written

    def step(self) -> StepRecord:
        """Run one step of the loop and record it (``ClosedLoop.step``'s errors pass)."""
        record = self.loop.step()
        self.record(record)
        return record

    def record(self, record: StepRecord) -> None:
        """Write one step to the log and add it to the verdict."""
        self.writer.write_step(record)
        self.verdict.add_step(record)
        if self.phases is not None:
            self.phases.add_step(record)
        self.safety.add_step(record.time, self._states(record))

    def _states(self, record: StepRecord) -> np.ndarray:
        """The step's states (robots, 5) in the safety tracker's order: the loop's arrays,
        reordered where the control order differs from the run's, else read robot by robot
        (a step without the fleet's arrays)."""
        fleet = record.fleet
        if fleet is not None:
            at = self._at(fleet.names)
            if at is not None:
                return fleet.state[at]
        states = {robot.name: robot.state for robot in record.robots}  # (control order)
        return np.array([states[n] for n in self.safety.names])

    def _at(self, names: tuple[str, ...]) -> np.ndarray | slice | None:
        """Where each of the tracker's robots is in ``names`` (``slice(None)``: in order);
        None when ``names`` are not all of them. Worked out once per order (the control
        order changes only with the formation)."""
        if self._order is None or self._order[0] is not names:
            index = {name: i for i, name in enumerate(names)}
            wanted = self.safety.names
            at: np.ndarray | slice | None = None
            if len(index) == len(names) == len(wanted) and all(n in index for n in wanted):
                at = np.array([index[n] for n in wanted], dtype=np.int64)
                if np.array_equal(at, np.arange(len(at))):
                    at = slice(None)  # (the loop's own array, not a copy)
            self._order = (names, at)
        return self._order[1]

    def aborted(self, exc: RunAborted) -> None:
        """Record the failed step an abort carries, when it has one."""
        if exc.record is not None:
            self.record(exc.record)

    def close(self, status: str, message: str = "") -> RunSummary:
        """Finalise the log: ``formcli.result`` with the status, the message, the loop's
        policy counts, the formation verdict and the safety verdict of the steps written.
        Returns what it wrote."""
        verdict = self.verdict.verdict(status=status)
        extra = {
            **self.loop.summary(),
            "formation": verdict.to_json(),
            "safety": self.safety.verdict().to_json(),
        }
        changes = [change.to_json() for change in self.loop.schedule.changes]
        if self.phases is not None:  # (a run without changes: as before)
            extra["formation"]["phases"] = self.phases.to_json(changes)
            extra["formation_changes"] = changes
        summary = RunSummary(status, self.writer.steps_written, message, extra=extra)
        self.writer.close(summary)
        return summary
