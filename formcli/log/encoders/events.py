"""Encoder of ``/events``: ``foxglove.Log`` messages, only when something happens.

``name`` is the robot. ``WARNING`` when a QP did not converge or a failure policy (``hold``,
``fallback:NAME``) was used, ``ERROR`` for ``abort``, ``INFO`` when a wheel torque reaches a
torque limit and when it leaves it (within ``LIMIT_TOLERANCE``); none for a robot ``SKIPPED``
by an abort (only the robot that failed has its events). Without torque limits (the scenario
text cannot be read) there are no limit events.
"""

from __future__ import annotations

from foxglove_schemas_protobuf.Log_pb2 import Log

from formcli.errors import counted
from formcli.log.topics import SKIPPED
from formcli.records import RobotStep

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
