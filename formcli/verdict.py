"""Whether a run's formation was reached: each follower's errors settle within a tolerance.

Stand-in written on the sweep branch against the interface the lead is building on main
(issue 9); main's module replaces this one when it lands.

A follower is *settled* from the first sample of the last stretch of samples whose distance
and angle errors are all within the tolerance to the end of the run. The formation is
*reached* when every follower settled at least ``hold_s`` before the end. Streaming: the
tracker keeps a few numbers per follower, whatever the number of steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .records import StepRecord


@dataclass(frozen=True)
class Tolerance:
    """Tolerance of the verdict (scenario: ``formation.tolerance``)."""

    distance_m: float = 0.01
    angle_deg: float = 0.5
    hold_s: float = 2.0


@dataclass(frozen=True)
class FollowerVerdict:
    settled_at_s: float | None
    max_distance_error_after_m: float | None
    max_angle_error_after_deg: float | None


@dataclass(frozen=True)
class FormationVerdict:
    reached: bool
    tolerance: Tolerance
    robots: dict[str, FollowerVerdict]
    end_s: float

    def unsettled(self) -> list[str]:
        """Followers that did not settle and hold for ``hold_s`` before the end."""
        hold = self.tolerance.hold_s
        return [
            name
            for name, v in self.robots.items()
            if v.settled_at_s is None or self.end_s - v.settled_at_s < hold
        ]

    def to_json(self) -> dict:
        t = self.tolerance
        return {
            "reached": self.reached,
            "tolerance": {"distance_m": t.distance_m, "angle_deg": t.angle_deg, "hold_s": t.hold_s},
            "robots": {
                name: {
                    "settled_at_s": v.settled_at_s,
                    "max_distance_error_after_m": v.max_distance_error_after_m,
                    "max_angle_error_after_deg": v.max_angle_error_after_deg,
                }
                for name, v in self.robots.items()
            },
        }

    def line(self) -> str:
        if self.reached:
            return "formation reached: every follower settled within tolerance"
        return f"formation not reached: {', '.join(self.unsettled())} did not settle"


@dataclass
class _Follower:
    since: float | None = None  # time of the first sample of the current stretch inside
    max_distance: float = 0.0
    max_angle: float = 0.0
    seen: bool = field(default=False)


class VerdictTracker:
    """Feeds on a run's samples; ``verdict(end_s)`` at any time."""

    def __init__(self, followers: Sequence[str], tolerance: Tolerance) -> None:
        self.tolerance = tolerance
        self._followers = {name: _Follower() for name in followers}

    def add(
        self, time_s: float, name: str, distance_error_m: float, angle_error_deg: float
    ) -> None:
        state = self._followers[name]
        d, a = abs(distance_error_m), abs(angle_error_deg)
        inside = bool(np.isfinite(d) and np.isfinite(a)) and (
            d <= self.tolerance.distance_m and a <= self.tolerance.angle_deg
        )
        state.seen = True
        if not inside:
            state.since = None
            return
        if state.since is None:
            state.since, state.max_distance, state.max_angle = time_s, d, a
        else:
            state.max_distance = max(state.max_distance, d)
            state.max_angle = max(state.max_angle, a)

    def add_step(self, record: StepRecord) -> None:
        for robot in record.robots:
            if robot.name in self._followers:
                self.add(
                    record.time,
                    robot.name,
                    robot.distance_error,
                    float(np.rad2deg(robot.angle_error)),
                )

    def verdict(self, end_s: float) -> FormationVerdict:
        robots = {
            name: FollowerVerdict(
                s.since,
                None if s.since is None else s.max_distance,
                None if s.since is None else s.max_angle,
            )
            for name, s in self._followers.items()
        }
        hold = self.tolerance.hold_s
        reached = all(
            v.settled_at_s is not None and end_s - v.settled_at_s >= hold for v in robots.values()
        )
        return FormationVerdict(reached, self.tolerance, robots, end_s)
