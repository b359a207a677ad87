"""Encoder of ``/events``: ``foxglove.Log`` messages, only when something happens.

``name`` is the robot. ``WARNING`` when a QP did not converge or a failure policy (``hold``,
``fallback:NAME``) was used, ``ERROR`` for ``abort``, ``INFO`` when a wheel torque reaches a
torque limit and when it leaves it (within ``LIMIT_TOLERANCE``); none for a robot ``SKIPPED``
by an abort (only the robot that failed has its events). Without torque limits (the scenario
text cannot be read) there are no limit events.

Safety events (:class:`SafetyEventEncoder`): ``ERROR`` when two bodies, or a body and an
obstacle, start to overlap (``COLLISION: a and b overlap by 0.123 m at step k (t = ...)``),
``WARNING`` when a robot's speed or turn rate goes beyond its limit (by more than the safety
verdict's tolerances, :mod:`formcli.safety`), and ``INFO`` when each ends.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.Log_pb2 import Log

from formcli.errors import counted
from formcli.log.topics import SKIPPED
from formcli.records import RobotStep, RunInfo, StepRecord
from formcli.safety import SafetyTracker, bodies

LIMIT_TOLERANCE = 1e-6
"""A wheel torque within this distance (N·m) of a torque limit counts as at the limit."""


class EventEncoder:
    """The events of a run; keeps each wheel's limit state between steps.

    Parameters
    ----------
    torque_limits : tuple of two lists, or None
        ``(min, max)`` wheel torque limits (N·m, right then left), ``-inf``/``inf`` when
        unbounded; None when unknown (no limit events).
    """

    def __init__(self, torque_limits: tuple[list[float], list[float]] | None) -> None:
        self.torque_limits = torque_limits
        self._bounds: tuple[float, float, float, float] | None = None
        if torque_limits is not None:
            lo, hi = torque_limits
            tol = LIMIT_TOLERANCE
            self._bounds = (lo[0] + tol, lo[1] + tol, hi[0] - tol, hi[1] - tol)
        self._limit_state: dict[str, list[str | None]] = {}  # per wheel: None, "min", "max"
        self._codes: np.ndarray | None = None  # the same, 0, 1, 2, by run-info index (fleet)

    def robot(
        self,
        events: list[Log],
        robot: RobotStep,
        index: int,
        time: float,
        tau_r: float,
        tau_l: float,
        policy: str,
    ) -> None:
        """Append the events of ``robot`` at step ``index`` (time ``time``, s) to ``events``.

        Their timestamps are left for the caller to set.
        """
        s = robot.solve
        if s.status == SKIPPED:  # no solver ran: only the robot that failed has events
            return
        name = robot.name
        bounds = self._bounds
        states: list[str | None] | None = None  # per wheel: None, "min", "max"
        if bounds is None:
            if s.converged and not policy:
                return
        else:
            lo_r, lo_l, hi_r, hi_l = bounds
            states = [
                "max" if tau_r >= hi_r else ("min" if tau_r <= lo_r else None),
                "max" if tau_l >= hi_l else ("min" if tau_l <= lo_l else None),
            ]
            if s.converged and not policy and states == self._limit_state.get(name, [None, None]):
                return  # the common case: nothing happened
        where = f"step {index} (t = {time:.3f} s)"
        if not s.converged:
            events.append(
                Log(
                    level=Log.WARNING,
                    name=name,
                    message=f"{name}: QP not converged at {where}: status {s.status}, "
                    f"{counted(int(s.iterations), 'iteration')}, residual {float(s.residual):.3g}",
                )
            )
        if policy:
            if policy == "abort":
                level, what = Log.ERROR, "the run is aborted"
            elif policy == "hold":
                level, what = Log.WARNING, "the previous torques are held"
            elif policy.startswith("fallback:"):
                level = Log.WARNING
                what = f"the QP is solved by the fallback solver {policy.split(':', 1)[1]}"
            else:
                level, what = Log.WARNING, "see the solver topic"
            message = f"{name}: failure policy {policy!r} at {where}: {what}"
            events.append(Log(level=level, name=name, message=message))
        if self.torque_limits is None or states is None:
            return
        lo, hi = self.torque_limits
        previous_states = self._limit_state.get(name, [None, None])
        for wheel, (label, tau) in enumerate((("right", tau_r), ("left", tau_l))):
            state, previous = states[wheel], previous_states[wheel]
            if state == previous:
                continue
            if state is not None:
                bound = hi[wheel] if state == "max" else lo[wheel]
                text = f"{label} torque at its {state} limit {bound:g} N·m"
            else:
                text = f"{label} torque off its {previous} limit ({tau:.4f} N·m)"
            events.append(Log(level=Log.INFO, name=name, message=f"{name}: {where}: {text}"))
        self._limit_state[name] = states

    def fleet(
        self,
        events: list[Log],
        step: StepRecord,
        torque: np.ndarray,
        converged: np.ndarray,
        policy: list[str],
        at: np.ndarray,
        count: int,
    ) -> None:
        """:meth:`robot` for every robot of ``step`` at once: the robots with nothing to
        report (converged, no policy, each wheel on the same side of its limits as before:
        the common case) are found by array arithmetic, and :meth:`robot` runs for the
        others, in the step's order (the same events as robot by robot).

        Parameters
        ----------
        torque : (R, 2) N·m; converged : (R,) bool; policy : list of str
            The step's robots, in its order.
        at : (R,) int
            Their indices in the run info, of ``count`` robots.
        """
        candidate = ~np.asarray(converged, dtype=bool)
        if any(policy):  # (no policy at most steps: no pass over the strings into an array)
            candidate |= np.fromiter(map(bool, policy), bool, len(policy))
        codes = None
        if self._bounds is not None:
            lo_r, lo_l, hi_r, hi_l = self._bounds
            # 0 none, 1 "min", 2 "max", both wheels at once (NaN: none)
            codes = (torque <= (lo_r, lo_l)).view(np.int8)
            codes[torque >= (hi_r, hi_l)] = 2
            if self._codes is None or len(self._codes) != count:
                self._codes = np.zeros((count, 2), dtype=np.int8)
            candidate |= (codes != self._codes[at]).any(axis=1)
        found = np.flatnonzero(candidate).tolist()
        if not found:  # (nothing to report: every robot's codes are those it had)
            return
        robots = step.robots
        index, time = int(step.index), step.time
        skipped = []
        for i in found:
            robot = robots[i]
            if robot.solve.status == SKIPPED:
                skipped.append(i)
            tau_r, tau_l = torque[i].tolist()
            self.robot(events, robot, index, time, tau_r, tau_l, policy[i])
        if codes is not None and self._codes is not None:
            keep = at[skipped]  # (a skipped robot's limit state stays: robot() skips it)
            kept = self._codes[keep]
            self._codes[at] = codes
            self._codes[keep] = kept


class SafetyEventEncoder:
    """The safety events of a run: when two bodies start and stop overlapping, a body enters
    and leaves an obstacle, a robot goes over and back within its speed or turn-rate limit
    (the judgement of :class:`formcli.safety.SafetyTracker`). A collision is ``ERROR``, a
    limit exceeded ``WARNING``, each end ``INFO``; ``name`` is the (first) robot.

    Parameters
    ----------
    info : RunInfo
        The run: its robots' bodies and limits, its obstacles.
    """

    def __init__(self, info: RunInfo) -> None:
        self._tracker = SafetyTracker(bodies(info), info.obstacles)
        self._names = self._tracker.names
        self._labels = [o.label(i) for i, o in enumerate(info.obstacles)]
        self._index = {name: i for i, name in enumerate(self._names)}
        # (robot, other, "robot"/"obstacle") -> (first step, deepest overlap m)
        self._touching: dict[tuple[int, int, str], tuple[int, float]] = {}
        self._over: dict[tuple[int, str], int] = {}  # (robot, "speed"/"turn rate") -> since

    def step(self, events: list[Log], step: StepRecord, state: np.ndarray | None = None) -> None:
        """Append the safety events of ``step`` to ``events`` (timestamps left to set).

        ``state``: the step's states (n, 5) in the run info's order (NaN for a robot the
        step lacks), when the caller has them as an array already; read from the step's
        records otherwise.
        """
        if state is None:
            state = np.full((len(self._names), 5), np.nan)
            for robot in step.robots:
                i = self._index.get(robot.name)
                if i is not None:
                    state[i] = robot.state
        where = _Where(step)  # (the step's text, made only for an event)
        pairs, inside = self._tracker.contacts(step.time, state[:, :2])
        now: dict[tuple[int, int, str], float] = {(i, j, "robot"): g for i, j, g in pairs}
        now.update({(i, o, "obstacle"): c for i, o, c in inside})
        index = int(step.index)
        for key, gap in now.items():
            if key in self._touching:
                since, deepest = self._touching[key]
                self._touching[key] = (since, max(deepest, -gap))
                continue
            self._touching[key] = (index, -gap)
            name, what = self._contact(key)
            text = f"COLLISION: {name} and {what} overlap by {-gap:.3g} m at {where}"
            events.append(Log(level=Log.ERROR, name=name, message=text))
        for key in [k for k in self._touching if k not in now]:
            since, deepest = self._touching.pop(key)
            name, what = self._contact(key)
            text = (
                f"{name} and {what} apart again at {where}, after "
                f"{counted(index - since, 'step')} overlapping (at most by {deepest:.3g} m)"
            )
            events.append(Log(level=Log.INFO, name=name, message=text))
        fast, turn = self._tracker.over_limits(state[:, 3], state[:, 4])
        if not self._over and not (fast.any() or turn.any()):  # (the common case)
            return
        for kind, over, values, unit in (
            ("speed", fast, state[:, 3], "m/s"),
            ("turn rate", turn, state[:, 4], "rad/s"),
        ):
            ongoing = {i for i, k in self._over if k == kind}
            for i in sorted(ongoing | {int(i) for i in np.flatnonzero(over)}):
                name = self._names[i]
                if over[i] and i not in ongoing:
                    self._over[(i, kind)] = index
                    text = (
                        f"{name}: {kind} {values[i]:.3f} {unit} beyond its limit "
                        f"{self._limit_text(i, kind)} at {where}"
                    )
                    events.append(Log(level=Log.WARNING, name=name, message=text))
                elif not over[i]:
                    since = self._over.pop((i, kind))
                    text = (
                        f"{name}: {kind} back within its limit at {where}, after "
                        f"{counted(index - since, 'step')} beyond it"
                    )
                    events.append(Log(level=Log.INFO, name=name, message=text))

    def _contact(self, key: tuple[int, int, str]) -> tuple[str, str]:
        """The robot and what it touches (a robot, or ``obstacles[i] (kind)``) of a contact."""
        i, other, kind = key
        return self._names[i], self._names[other] if kind == "robot" else self._labels[other]

    def _limit_text(self, i: int, kind: str) -> str:
        body = self._tracker.bodies[i]
        if kind == "speed" and body.speed_limits is not None:
            return f"[{body.speed_limits[0]:g}, {body.speed_limits[1]:g}] m/s"
        return f"+-{body.turn_rate_limit:g} rad/s"


class _Where:
    """``step N (t = T s)`` of a step, formatted when an event's text asks for it (most
    steps have no safety event: formatting it every step took 2 us)."""

    __slots__ = ("_step",)

    def __init__(self, step: StepRecord) -> None:
        self._step = step

    def __format__(self, spec: str) -> str:
        return f"step {int(self._step.index)} (t = {self._step.time:.3f} s)"
