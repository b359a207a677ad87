"""Formations that change during a run (issue 21): the phases of ``formation.schedule``,
when each begins, and who takes which slot (``formation.assign``).

Phase 0 is ``formation.followers``; phase i (i >= 1) is ``formation.schedule[i - 1]``, which
begins at the first step whose start meets its ``at`` (a time, the time the root leader's
waypoints reference reaches a point, or a distance the first root leader has travelled), and
never before the phase ahead of it. With ``assign: optimal`` the followers take the slots of
each phase (at the start and at every change) by least total squared distance from where
they are to where the slots are then (``scipy.optimize.linear_sum_assignment``): the slots'
positions are the formation's ideal poses about the root leaders' measured poses, so that a
slot whose leader is another slot moves with the robot that takes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formcli.model import formation
from formcli.scenario import Scenario


@dataclass(frozen=True)
class Slot:
    """One follower's place in a phase: whom it follows and where (after assignment)."""

    name: str  # the robot that takes the slot
    leader: str
    distance: float  # m
    angle: float  # rad
    mode: str  # "rigid" or "trail"


@dataclass(frozen=True)
class Change:
    """A phase that began: at which step, why, and who took which slot."""

    phase: int
    step: int
    time_s: float
    at: str  # what triggered it, as the scenario says it ("time_s 20", "start", ...)
    assignment: dict[str, str]  # slot (the name the scenario gives it) -> robot

    def message(self) -> str:
        """The change as one line for the log's ``/events``."""
        moved = [f"{robot} -> {slot}" for slot, robot in self.assignment.items()]
        taken = "; slots: " + ", ".join(moved) if moved else ""
        what = "formation" if self.phase == 0 else f"formation change to phase {self.phase}"
        return f"{what} at step {self.step} (t = {self.time_s:.3f} s, {self.at}){taken}"

    def to_json(self) -> dict:
        return {
            "phase": self.phase,
            "step": self.step,
            "time_s": self.time_s,
            "at": self.at,
            "assignment": dict(self.assignment),
        }


class Schedule:
    """The phases of a scenario and the next one's trigger.

    Parameters
    ----------
    scenario : Scenario
    """

    def __init__(self, scenario: Scenario) -> None:
        shape = scenario.formation
        self.scenario = scenario
        self.optimal = shape.assign == "optimal"
        self.entries = [shape.followers] + [entry.followers for entry in shape.schedule]
        self.triggers = [None] + [entry.at for entry in shape.schedule]
        self.phase = 0
        self.travelled_m = 0.0  # by the first root leader, along its positions
        self._last_root: np.ndarray | None = None
        self.changes: list[Change] = []

    @property
    def changes_formation(self) -> bool:
        """Anything to do beyond ``formation.followers`` as named."""
        return self.optimal or len(self.entries) > 1

    def start(self, states: dict[str, np.ndarray]) -> list[Slot]:
        """Phase 0's slots, assigned from the robots' poses ``states`` (name -> (3,) or
        more), recorded as a change at step 0 when ``assign: optimal``."""
        slots, assignment = self._slots(0, states)
        if self.optimal:
            self.changes.append(Change(0, 0, 0.0, "start", assignment))
        return slots

    def due(self, step: int, dt: float, root_position: np.ndarray) -> bool:
        """Whether the next phase begins at step ``step`` (its start at ``step * dt`` s);
        ``root_position`` (2,): the first root leader's position then (m)."""
        if self._last_root is not None:
            self.travelled_m += float(np.hypot(*(root_position - self._last_root)))
        self._last_root = np.array(root_position[:2], dtype=float)
        nxt = self.phase + 1
        if nxt >= len(self.entries):
            return False
        at = self.triggers[nxt]
        now = step * dt
        if at.time_s is not None:
            return now >= at.time_s - 1e-9 * dt
        if at.waypoint is not None:
            return now >= self._waypoint_time(at.waypoint) - 1e-9 * dt
        return self.travelled_m >= at.distance_m

    def advance(self, step: int, dt: float, states: dict[str, np.ndarray]) -> list[Slot]:
        """Begin the next phase at step ``step``: its slots, assigned from ``states``."""
        self.phase += 1
        slots, assignment = self._slots(self.phase, states)
        at = self.triggers[self.phase]
        label = next(
            f"{key} {getattr(at, key):g}"
            for key in ("time_s", "waypoint", "distance_m")
            if getattr(at, key) is not None
        )
        self.changes.append(Change(self.phase, step, step * dt, label, assignment))
        return slots

    def _waypoint_time(self, index: int) -> float:
        reference = self.scenario.reference_of(self.scenario.root)
        points = np.asarray(reference.points, dtype=float)
        length = float(np.sum(np.hypot(*np.diff(points[: index + 1], axis=0).T)))
        return length / reference.speed

    def _slots(self, phase: int, states: dict[str, np.ndarray]) -> tuple[list[Slot], dict]:
        followers = self.entries[phase]
        names = [f.name for f in followers]
        assignment = {name: name for name in names}
        if self.optimal and names:
            assignment = optimal_assignment(followers, states, self.scenario.formation.convention)
        slots = [
            Slot(
                name=assignment[f.name],
                leader=assignment.get(f.leader, f.leader),
                distance=f.distance,
                angle=float(np.deg2rad(f.angle_deg)),
                mode=f.mode,
            )
            for f in followers
        ]
        return slots, assignment


def slot_positions(
    followers: list, states: dict[str, np.ndarray], convention: str
) -> dict[str, np.ndarray]:
    """Each slot's ideal pose (3,) about the root leaders' poses in ``states``: a slot's
    leader's ideal pose moved by its distance and angle, the leader's heading kept."""
    by_name = {f.name: f for f in followers}
    out: dict[str, np.ndarray] = {}

    def pose(name: str) -> np.ndarray:
        if name not in by_name:
            return np.asarray(states[name][:3], dtype=float)
        if name not in out:
            f = by_name[name]
            lead = pose(f.leader)
            out[name] = formation.desired_poses(
                lead, f.distance, np.deg2rad(f.angle_deg), convention
            )[0]
        return out[name]

    for name in by_name:
        pose(name)
    return out


def optimal_assignment(
    followers: list, states: dict[str, np.ndarray], convention: str
) -> dict[str, str]:
    """Slot (its name in ``followers``) -> robot, of least total squared distance from the
    robots' positions in ``states`` to the slots' (``slot_positions``)."""
    from scipy.optimize import linear_sum_assignment

    slots = slot_positions(followers, states, convention)
    names = [f.name for f in followers]
    robots = np.array([states[name][:2] for name in names], dtype=float)
    places = np.array([slots[name][:2] for name in names], dtype=float)
    cost = np.sum((robots[:, None, :] - places[None, :, :]) ** 2, axis=2)  # robot x slot
    rows, cols = linear_sum_assignment(cost)
    return {names[int(c)]: names[int(r)] for r, c in zip(rows, cols, strict=True)}
