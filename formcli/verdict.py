"""The formation verdict: was the formation reached, and held to the end of the run?

A follower is *within tolerance* at a step when its distance error and its angle error to its
leader are both within the scenario's ``formation.tolerance`` (``distance_m``, ``angle_deg``;
a non-finite error is outside). Its ``settled_at_s`` is the time of the first step of the run
of steps, lasting to the end, in which it stays within tolerance (``None`` when the last step
is outside). The formation is *held* when every follower settled at least ``hold_s``
before the end of the run (the time of the last step recorded): a follower that only passes
through its slot, or enters it in the last moments, does not count. It is *reached* when it
was held and the run completed: a run that aborted, was interrupted or whose log is
unfinished did not show that its controller forms and keeps the formation, whatever its
followers did until it stopped, so it never reads as a success (the verdict says how far
they held, until when, and why the run stopped).

The judgement streams: :class:`VerdictTracker` keeps a few numbers per follower, whatever the
number of steps, so that ``formcli run`` judges as it goes and ``formcli inspect`` judges a
log of any length in constant memory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from formcli.records import Tolerance, wrap

if TYPE_CHECKING:
    from formcli.records import StepRecord

#: Slack on ``hold_s`` for times that are sums of ``dt`` (s).
_TIME_SLACK = 1e-9

#: The status of a run that went to its end (``RunSummary.status``).
COMPLETED = "completed"

#: How a run that stopped early stopped, and what its last step was: ``status`` ->
#: (what happened, the last step's name) for :meth:`FormationVerdict.line`.
_STOPS = {
    "aborted": ("the run aborted", "the abort"),
    "interrupted": ("the run was interrupted", "the interruption"),
    "unfinished": (
        "the log is unfinished (the run was killed or is still running)",
        "its last step",
    ),
}


@dataclass(frozen=True)
class FollowerVerdict:
    """One follower's judgement.

    Attributes
    ----------
    settled_at_s : float or None
        Time (s) from which it stays within tolerance to the end; None if it never does.
    max_distance_error_after_m, max_angle_error_after_deg : float or None
        Largest ``|distance error|`` (m) and ``|angle error|`` (deg) from ``settled_at_s``
        on; None when it did not settle.
    first_settled_at_s : float or None
        Start (s) of the first stay within tolerance that lasted ``hold_s`` (to the end or
        not), else of the stay to the end (``settled_at_s``); None when neither.
    max_distance_error_after_first_settle_m, max_angle_error_after_first_settle_deg : float
    or None
        Largest errors (m, deg) from ``first_settled_at_s`` to the end: above the tolerance
        when the formation broke after it first settled; None when it never settled.
    """

    settled_at_s: float | None
    max_distance_error_after_m: float | None
    max_angle_error_after_deg: float | None
    first_settled_at_s: float | None = None
    max_distance_error_after_first_settle_m: float | None = None
    max_angle_error_after_first_settle_deg: float | None = None

    def broke(self, tolerance: Tolerance) -> bool:
        """It left the tolerance after it first settled (for ``hold_s``)."""
        d = self.max_distance_error_after_first_settle_m
        a = self.max_angle_error_after_first_settle_deg
        return (d is not None and d > tolerance.distance_m) or (
            a is not None and a > tolerance.angle_deg
        )


@dataclass(frozen=True)
class FormationVerdict:
    """Whether the formation was reached and held.

    Attributes
    ----------
    reached : bool
        The formation was held (``held``) and the run completed (``status``).
    tolerance : Tolerance
    robots : dict of str to FollowerVerdict
        Per follower, in control order.
    end_s : float
        Time of the last step judged (s).
    status : str
        The run's status: ``"completed"``, or ``"aborted"``, ``"interrupted"``,
        ``"unfinished"`` for a run that stopped before its end.
    held : bool or None
        Every follower settled at least ``tolerance.hold_s`` before ``end_s``, whether or not
        the run completed; None (given) means ``reached``.
    """

    reached: bool
    tolerance: Tolerance
    robots: dict[str, FollowerVerdict]
    end_s: float
    status: str = COMPLETED
    held: bool | None = None

    def __post_init__(self) -> None:
        if self.held is None:
            object.__setattr__(self, "held", self.reached)

    @property
    def completed(self) -> bool:
        """The run went to its end (status ``"completed"``)."""
        return self.status == COMPLETED

    def held_s(self, name: str) -> float:
        """How long follower ``name`` stayed within tolerance up to the end (s); 0 if never."""
        settled = self.robots[name].settled_at_s
        return 0.0 if settled is None else self.end_s - settled

    def unsettled(self) -> list[str]:
        """Followers that did not settle ``hold_s`` before the end, in control order."""
        return [
            name
            for name in self.robots
            if self.held_s(name) + _TIME_SLACK < self.tolerance.hold_s
            or self.robots[name].settled_at_s is None
        ]

    def to_json(self) -> dict:
        """``{"reached", "tolerance": {...}, "robots": {NAME: {...}}, "held", "run_status",
        "reason"}`` (JSON-able); ``reason`` is None when reached, else why not (text)."""
        return {
            "reached": self.reached,
            "tolerance": asdict(self.tolerance),
            "robots": {name: asdict(v) for name, v in self.robots.items()},
            "held": self.held,
            "run_status": self.status,
            "reason": self.reason(),
            "broken_after_settling": self.broken(),
        }

    def broken(self) -> list[str]:
        """Followers that left the tolerance after they first settled, in control order."""
        return [name for name, v in self.robots.items() if v.broke(self.tolerance)]

    def line(self, safe: bool = True) -> str:
        """One line for a person: reached, or which followers did not settle and how close,
        or how the run stopped before its end.

        ``formation reached`` starts the line only for a formation held at the end that
        never broke after it first settled, in a run that was ``safe`` (the safety verdict,
        :mod:`formcli.safety`); a formation held at the end of a run that broke it mid-run
        or was not safe reads ``formation held at the end only, ...`` (docs/SAFETY.md).
        """
        if not self.robots and self.completed:
            return "formation: no followers to judge"
        if self.reached:
            last = max(v.settled_at_s or 0.0 for v in self.robots.values())
            held = (
                f"every follower within {self._within()} from t = {last:.2f} s to the end "
                f"({self.end_s:.2f} s)"
            )
            broken = self.broken()
            if not broken and safe:
                return f"formation reached: {held}"
            buts = []
            if broken:
                buts.append(f"it broke mid-run ({self._breaks(broken)})")
            if not safe:
                buts.append("the run was NOT safe (the safety line)")
            return f"formation held at the end only, {' and '.join(buts)}: {held}"
        return f"formation NOT reached: {self.reason()}"

    def _breaks(self, names: list[str]) -> str:
        """``b up to 0.31 m / 33.0 deg after settling at t = 12.30 s`` per follower."""
        parts = []
        for name in names:
            v = self.robots[name]
            d = v.max_distance_error_after_first_settle_m or 0.0
            a = v.max_angle_error_after_first_settle_deg or 0.0
            parts.append(
                f"{name} up to {d:.3g} m / {a:.3g} deg off after settling at "
                f"t = {v.first_settled_at_s or 0.0:.2f} s"
            )
        return "; ".join(parts)

    def reason(self) -> str | None:
        """Why the formation was not reached (the end of :meth:`line`); None if it was."""
        if self.reached:
            return None
        if not self.completed:
            return self._stopped_early()
        tol = self.tolerance
        parts = []
        for name in self.unsettled():
            settled = self.robots[name].settled_at_s
            if settled is None:
                parts.append(f"{name} (not within tolerance at the end)")
            else:
                parts.append(f"{name} (settled only at t = {settled:.2f} s)")
        reason = (
            f"{', '.join(parts)}; tolerance {self._within()} held for {tol.hold_s:g} s "
            f"before the end ({self.end_s:.2f} s)"
        )
        if self.end_s + _TIME_SLACK < tol.hold_s:
            # Otherwise a short run formed from its first step reads as a follower that
            # settled too late.
            reason += (
                "; the run is shorter than the hold time, so no formation can be reached: "
                "run longer or lower formation.tolerance.hold_s"
            )
        return reason

    def _within(self) -> str:
        return f"{self.tolerance.distance_m:g} m / {self.tolerance.angle_deg:g} deg"

    def _stopped_early(self) -> str:
        """Why a run that stopped early reached no formation, and how far its followers
        held until it stopped (no hint on the hold time: the run was meant to be longer)."""
        what, last_step = _STOPS.get(self.status, (f"the run ended {self.status}", "then"))
        within = self._within()
        stop = f"{what} at t = {self.end_s:.2f} s"
        if not self.robots:
            return f"{stop}; no followers to judge"
        outside = [name for name, v in self.robots.items() if v.settled_at_s is None]
        if outside:
            return f"{stop}; not within {within} at {last_step}: {', '.join(outside)}"
        since = max(v.settled_at_s or 0.0 for v in self.robots.values())
        return (
            f"{stop}; every follower was within {within} from t = {since:.2f} s until {last_step}"
        )

    @classmethod
    def from_json(cls, data: dict, end_s: float = math.nan) -> FormationVerdict:
        """The verdict written by :meth:`to_json` (as stored in a log's metadata; a verdict
        written before ``run_status`` and ``held`` existed is of a completed run)."""
        reached = bool(data["reached"])
        return cls(
            reached=reached,
            tolerance=Tolerance(**data["tolerance"]),
            robots={name: FollowerVerdict(**v) for name, v in data["robots"].items()},
            end_s=end_s,
            status=str(data.get("run_status", COMPLETED)),
            held=bool(data.get("held", reached)),
        )


class VerdictTracker:
    """Judges a run step by step in constant memory.

    Every follower's numbers are arrays, so that a step of the whole fleet is judged by
    array arithmetic (:meth:`add_step`); :meth:`add` judges one follower the same way.

    Parameters
    ----------
    followers : sequence of str
        The followers to judge (the root leader has no formation error).
    tolerance : Tolerance
    """

    def __init__(self, followers: Sequence[str], tolerance: Tolerance) -> None:
        self.tolerance = tolerance
        self._names = list(dict.fromkeys(followers))
        self._index = {name: i for i, name in enumerate(self._names)}
        count = len(self._names)
        # NaN for None: the start of the current stay within tolerance, and its maxima
        self._settled = np.full(count, np.nan)
        self._max_distance = np.zeros(count)
        self._max_angle = np.zeros(count)
        # since the first stay within tolerance that lasted hold_s: its start, the maxima
        self._first = np.full(count, np.nan)
        self._first_distance = np.zeros(count)
        self._first_angle = np.zeros(count)
        self._end = math.nan
        self._order: tuple[Sequence[str], np.ndarray | slice, np.ndarray | slice] | None = None

    def add(
        self, time_s: float, name: str, distance_error_m: float, angle_error_deg: float
    ) -> None:
        """One follower's errors at one step (times in increasing order)."""
        at = self._index.get(name)
        if at is None:
            return
        self._add(
            float(time_s),
            np.array([at]),
            np.array([distance_error_m], dtype=float),
            np.array([angle_error_deg], dtype=float),
        )

    def add_steps(
        self,
        time_s: np.ndarray,
        names: Sequence[str],
        distance_error: np.ndarray,
        angle_error: np.ndarray,
    ) -> None:
        """Consecutive steps of the robots ``names`` (a log's, the root leader among them is
        left out): ``time_s`` (k,) s, ``distance_error`` (k, n) m and ``angle_error`` (k, n)
        deg, robots in the order of ``names``; the same verdict as :meth:`add` of each
        robot-step, a step of every follower at once."""
        rows, at = self._rows(names)
        distance_error, angle_error = distance_error[:, rows], angle_error[:, rows]
        for s, t in enumerate(np.asarray(time_s, dtype=float).tolist()):
            self._add(t, at, distance_error[s], angle_error[s])

    def _add(
        self,
        time_s: float,
        at: np.ndarray | slice,
        distance_error: np.ndarray,
        angle_error: np.ndarray,
    ) -> None:
        """The errors (m, deg) of the followers ``at`` (indices, each once, or a slice of
        them: ``_rows``) at ``time_s``."""
        if isinstance(at, np.ndarray) and not at.size:
            return
        self._end = time_s if math.isnan(self._end) else max(self._end, time_s)
        d, a = np.abs(distance_error), np.abs(angle_error)
        tol = self.tolerance
        # (a NaN error, of a run that stops, is left out of the maxima: fmax)
        had_first = ~np.isnan(self._first[at])
        within = (d <= tol.distance_m) & (a <= tol.angle_deg)  # NaN is outside too
        if isinstance(at, slice) and had_first.all() and within.all():
            # The steady state of a formation held: every follower within tolerance since a
            # stay that lasted, and still within. Its stay goes on (settled unchanged, no new
            # first stay): only the maxima grow, written in place into the views.
            settled = self._settled[at]
            if not np.isnan(settled).any():
                for maxima, error in (
                    (self._first_distance, d),
                    (self._first_angle, a),
                    (self._max_distance, d),
                    (self._max_angle, a),
                ):
                    np.fmax(maxima[at], error, out=maxima[at])
                return
        self._first_distance[at] = np.where(
            had_first, np.fmax(self._first_distance[at], d), self._first_distance[at]
        )
        self._first_angle[at] = np.where(
            had_first, np.fmax(self._first_angle[at], a), self._first_angle[at]
        )
        settled = self._settled[at]
        new = within & np.isnan(settled)
        settled = np.where(within, np.where(new, time_s, settled), np.nan)
        self._settled[at] = settled
        self._max_distance[at] = np.where(
            new, d, np.where(within, np.fmax(self._max_distance[at], d), self._max_distance[at])
        )
        self._max_angle[at] = np.where(
            new, a, np.where(within, np.fmax(self._max_angle[at], a), self._max_angle[at])
        )
        held = within & ~had_first & (time_s - settled + _TIME_SLACK >= tol.hold_s)
        if held.any():
            first = at[held] if isinstance(at, np.ndarray) else at.start + np.flatnonzero(held)
            self._first[first] = settled[held]
            self._first_distance[first] = self._max_distance[first]
            self._first_angle[first] = self._max_angle[first]

    def _rows(self, names: Sequence[str]) -> tuple[np.ndarray | slice, np.ndarray | slice]:
        """Which of ``names`` (a step's robots, in order) are followers judged here, and
        their indices here, each as a slice when it is a run of consecutive indices (a
        fleet's followers in order: views and in-place writes instead of gathers and
        scatters); kept for the next step with the same names."""
        order = self._order
        if order is None or not (order[0] is names or order[0] == names):
            rows = [j for j, name in enumerate(names) if name in self._index]
            at = [self._index[names[j]] for j in rows]
            order = self._order = (names, _run_or_index(rows), _run_or_index(at))
        return order[1], order[2]

    def add_step(self, record: StepRecord) -> None:
        """Every follower of one closed-loop step (robots skipped by an abort included: their
        state at the start of the step is measured like the others')."""
        names, distance_error, angle_error = step_errors(record)
        rows, at = self._rows(names)
        self._add(record.time, at, distance_error[rows], angle_error[rows])

    def verdict(self, end_s: float | None = None, status: str = COMPLETED) -> FormationVerdict:
        """The verdict at ``end_s`` (s; default: the last step added) of a run of ``status``
        (``"completed"``, or how it stopped early: then the formation is not reached)."""
        end = self._end if end_s is None else end_s
        robots = {}
        columns = zip(
            self._names,
            self._settled.tolist(),
            self._max_distance.tolist(),
            self._max_angle.tolist(),
            self._first.tolist(),
            self._first_distance.tolist(),
            self._first_angle.tolist(),
            strict=True,
        )
        for name, settled, d_max, a_max, first, d_first, a_first in columns:
            settled = None if math.isnan(settled) else settled
            first = None if math.isnan(first) else first
            if first is None and settled is not None:  # settled less than hold_s ago
                first, d_first, a_first = settled, d_max, a_max
            after_first = (first, d_first, a_first) if first is not None else (None, None, None)
            if settled is None:
                robots[name] = FollowerVerdict(None, None, None, *after_first)
            else:
                robots[name] = FollowerVerdict(settled, d_max, a_max, *after_first)
        hold = self.tolerance.hold_s
        held = all(
            v.settled_at_s is not None and end - v.settled_at_s + _TIME_SLACK >= hold
            for v in robots.values()
        )
        reached = held and status == COMPLETED
        return FormationVerdict(reached, self.tolerance, robots, end, status, held)


def step_errors(record: StepRecord) -> tuple[Sequence[str], np.ndarray, np.ndarray]:
    """Every robot's name, distance error (m) and angle error (deg, wrapped to (-180, 180])
    of one step, in the record's order: from its ``fleet`` arrays when it has them, else
    from its robots (``RobotStep.distance_error``, ``angle_error``, element-wise alike)."""
    fleet = getattr(record, "fleet", None)
    if fleet is not None:
        names = fleet.names
        distance, desired_distance = fleet.distance, fleet.desired_distance
        angle, desired_angle = fleet.angle, fleet.desired_angle
    else:
        robots = record.robots
        names = [r.name for r in robots]
        count = len(robots)
        distance = np.fromiter((r.distance for r in robots), float, count)
        desired_distance = np.fromiter((r.desired_distance for r in robots), float, count)
        angle = np.fromiter((r.angle for r in robots), float, count)
        desired_angle = np.fromiter((r.desired_angle for r in robots), float, count)
    return names, distance - desired_distance, np.degrees(wrap(angle - desired_angle))


def _run_or_index(index: list[int]) -> np.ndarray | slice:
    """``index`` as ``slice(a, a + len(index))`` when it is ``a, a + 1, ...``, else an array."""
    if index and index == list(range(index[0], index[0] + len(index))):
        return slice(index[0], index[0] + len(index))
    return np.array(index, dtype=np.int64)


class PhaseTracker:
    """Judges each phase of a formation schedule on its own (issue 21): a follower's
    ``settled_at_s`` in a phase is the start of its last stretch within tolerance before the
    phase ends, its ``settle_time_s`` that time after the phase began, and the phase is
    *settled* when every follower settled at least ``hold_s`` before the phase's end (the
    next change, or the run's last step). Steps come in order, each with its ``phase``.

    Parameters
    ----------
    followers : sequence of str
    tolerance : Tolerance
    """

    def __init__(self, followers: Sequence[str], tolerance: Tolerance) -> None:
        self.followers = list(followers)
        self.tolerance = tolerance
        self._phases: list[tuple[int, float, VerdictTracker]] = []
        self._last = math.nan

    def add_step(self, record: StepRecord) -> None:
        """Every follower of one step, judged in the step's phase."""
        phase = int(getattr(record, "phase", 0))
        if not self._phases or self._phases[-1][0] != phase:
            self._phases.append(
                (phase, float(record.time), VerdictTracker(self.followers, self.tolerance))
            )
        self._phases[-1][2].add_step(record)
        self._last = float(record.time)

    def to_json(self, changes: Sequence[dict] = ()) -> list[dict]:
        """Per phase: ``{"phase", "start_s", "end_s", "at", "settled", "settle_time_s",
        "robots": {NAME: {"settled_at_s", "settle_time_s"}}}``; ``at`` from ``changes``
        (``Change.to_json`` of the loop's schedule), ``settle_time_s`` the latest
        follower's (None when one did not settle)."""
        at = {c["phase"]: c["at"] for c in changes}
        out = []
        for j, (phase, start, tracker) in enumerate(self._phases):
            end = self._phases[j + 1][1] if j + 1 < len(self._phases) else self._last
            verdict = tracker.verdict(end)
            robots = {
                name: {
                    "settled_at_s": v.settled_at_s,
                    "settle_time_s": None if v.settled_at_s is None else v.settled_at_s - start,
                }
                for name, v in verdict.robots.items()
            }
            times = [r["settle_time_s"] for r in robots.values()]
            out.append(
                {
                    "phase": phase,
                    "start_s": start,
                    "end_s": end,
                    "at": at.get(phase, "start"),
                    "settled": bool(verdict.held),
                    "settle_time_s": None if None in times else max(times, default=0.0),
                    "robots": robots,
                }
            )
        return out
