"""The safety verdict: did the robots' bodies stay apart and clear of the obstacles, and
within their speed and turn-rate limits?

Each robot is a disc of its ``radius`` (m) about its position. At every logged step (the
state at the start of the step) the judgement looks at

- every pair of robots: their *gap* is the distance between the centres minus the sum of the
  radii; a gap below zero is an overlap (a collision);
- every robot and every obstacle: its *clearance* is the signed distance from the robot's
  centre to the obstacle's shape (negative inside) minus the robot's radius; below zero is a
  collision too (a moving circle is where its ``center + velocity * t`` puts it);
- every robot's forward speed ``u`` against its ``speed_limits`` ``[min, max]`` (m/s) and its
  turn rate against ``[-turn_rate_limit, turn_rate_limit]`` (rad/s): a step outside by more
  than ``SPEED_TOLERANCE`` / ``TURN_RATE_TOLERANCE`` is a limit violation (the controller's
  limits are soft, so a violation within the solver's tolerance is not counted).

A run is *safe* when no step had a collision and no robot-step exceeded a limit.

The judgement streams (:class:`SafetyTracker` keeps a few numbers per robot whatever the number
of steps) and costs about linear in the robots per step: a grid of cells
(``proximity.closest_pairs``, compiled) finds each robot's nearest neighbour and the pairs
close enough to overlap or to be the closest pair, exactly as comparing every pair would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formcli.model.proximity import closest_pairs
from formcli.records import DEFAULT_RADIUS_M, Obstacle

SPEED_TOLERANCE = 0.005
"""A forward speed more than this beyond a speed limit (m/s) is a violation."""

TURN_RATE_TOLERANCE = 0.005
"""A turn rate more than this beyond the turn-rate limit (rad/s) is a violation."""

_LAST_PAIRS: list[tuple[bytes, bytes, tuple] | None] = [None]
"""The radii's and positions' bytes and :meth:`SafetyTracker._step_pairs` of its last call:
one search a step for the run's verdict and the log's contacts, which judge it apart."""


TIE_M = 1e-9
"""Distances (m) within this of each other are a tie, which goes to the first: the robot of
the lowest index, then the earliest step. Two robots placed symmetrically are at distances
that differ by rounding only (1e-14 m), and rounding differs between CPUs: it must not choose
which robot or which step the verdict names."""


def _first_least(values: np.ndarray, axis: int | None = None, least: Any = None) -> Any:
    """The index of the first of ``values`` within :data:`TIE_M` of their least, along
    ``axis`` (``None``: of the flattened array, C order); ``values`` hold no NaN. ``least``:
    their least, when the caller has it already (``axis`` None)."""
    if least is None:
        least = np.min(values, axis=axis, keepdims=axis is not None)
    return np.argmax(values <= least + TIE_M, axis=axis)


def _first_most(values: np.ndarray) -> Any:
    """The flat index of the first of ``values`` within :data:`TIE_M` of their largest."""
    return _first_least(-values)


@dataclass(frozen=True)
class Body:
    """One robot's body and motion limits, as the safety verdict judges them.

    Attributes
    ----------
    name : str
    radius : float
        Body radius (m).
    speed_limits : tuple of two floats, or None
        ``(min, max)`` forward speed (m/s); None when unknown (not judged).
    turn_rate_limit : float or None
        Largest ``|omega|`` (rad/s); None when unknown (not judged).
    """

    name: str
    radius: float = DEFAULT_RADIUS_M
    speed_limits: tuple[float, float] | None = None
    turn_rate_limit: float | None = None


def signed_distance(obstacle: Obstacle, xy: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points to an obstacle's shape, negative inside.

    Parameters
    ----------
    obstacle : Obstacle
    xy : np.ndarray
        Shape (k, n, 2): n points at each of k steps (m).
    time_s : np.ndarray
        Shape (k,): the steps' times (s), for a moving circle.

    Returns
    -------
    np.ndarray
        Shape (k, n).
    """
    if obstacle.kind in ("circle", "moving_circle"):
        center = np.asarray(obstacle.center_at(time_s))[:, None, :]  # (k, 1, 2)
        return circle_distance(xy, center, obstacle.radius)[0]
    pts = np.asarray(obstacle.points, dtype=float)
    if obstacle.kind == "wall":
        return segment_distance(xy, pts[0], pts[1])[0] - obstacle.thickness / 2
    return convex_distance(xy, pts)[0]


# The shapes' geometry, one for the verdict (above) and the MPC's obstacle rows
# (formcli.scenario.obstacles): points ``xy`` (..., 2) m; each returns the signed distance
# (...,) m, negative inside, and the unit normal (..., 2) pointing away from the shape (the
# distance's gradient).


def _unit(vectors: np.ndarray, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lengths (...,) and unit vectors (..., 2) of ``vectors``; ``fallback`` where a length
    is 0."""
    length = np.hypot(vectors[..., 0], vectors[..., 1])
    safe = length > 1e-12
    unit = np.where(safe[..., None], vectors / np.where(safe, length, 1.0)[..., None], fallback)
    return length, unit


def circle_distance(
    xy: np.ndarray, center: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance and normal of a disc of ``radius`` (m) about ``center`` (broadcast
    against ``xy``); the normal is +x at the centre itself."""
    length, unit = _unit(xy - center, np.array([1.0, 0.0]))
    return length - radius, unit


def segment_distance(xy: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from ``xy`` to the segment ``a``-``b`` (2,) and the normal; on the segment
    itself the normal is its left side (+x for a segment of no length)."""
    ab = b - a
    length2 = float(ab @ ab)
    if length2 == 0.0:
        return _unit(xy - a, np.array([1.0, 0.0]))
    t = np.clip(((xy - a) @ ab) / length2, 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return _unit(xy - nearest, np.array([-ab[1], ab[0]]) / math.sqrt(length2))


def convex_distance(xy: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance and normal of a convex polygon of ``corners`` (c, 2), either winding:
    outside, the distance to its nearest edge (the first of equals); inside, the largest
    signed distance to its edges' lines (negative) and that edge's outward normal."""
    best = np.full(xy.shape[:-1], np.inf)
    normal = np.zeros(xy.shape)
    ends = np.roll(corners, -1, axis=0)
    for a, b in zip(corners, ends, strict=True):
        d, n = segment_distance(xy, a, b)
        closer = d < best
        best = np.where(closer, d, best)
        normal = np.where(closer[..., None], n, normal)
    edges = ends - corners
    area2 = float(np.sum(corners[:, 0] * ends[:, 1] - ends[:, 0] * corners[:, 1]))
    outward = np.column_stack([edges[:, 1], -edges[:, 0]]) * (1.0 if area2 >= 0 else -1.0)
    outward /= np.maximum(np.hypot(outward[:, 0], outward[:, 1]), 1e-300)[:, None]
    offsets = np.einsum("...ej,ej->...e", xy[..., None, :] - corners, outward)  # (..., c)
    edge = np.argmax(offsets, axis=-1)
    deepest = np.take_along_axis(offsets, edge[..., None], axis=-1)[..., 0]
    inside = deepest <= 0.0
    return np.where(inside, deepest, best), np.where(inside[..., None], outward[edge], normal)


@dataclass
class RobotSafety:
    """One robot's safety record (what :meth:`SafetyVerdict.to_json` lists per robot).

    Attributes
    ----------
    radius_m : float
    collision_steps : int
        Steps at which its body overlapped another robot's or an obstacle.
    min_distance_m : float or None
        Smallest centre distance to another robot (m); None with one robot.
    nearest : str or None
        That robot.
    min_obstacle_clearance_m : float or None
        Smallest clearance to an obstacle (m, negative when inside); None without obstacles.
    speed : list of two floats or None
        Smallest and largest forward speed (m/s).
    max_abs_omega : float or None
        Largest ``|omega|`` (rad/s).
    speed_limits : list of two floats or None
    turn_rate_limit : float or None
    speed_violations, turn_rate_violations : int
        Steps over the speed and the turn-rate limit.
    """

    radius_m: float
    collision_steps: int = 0
    min_distance_m: float | None = None
    nearest: str | None = None
    min_obstacle_clearance_m: float | None = None
    speed: list[float] | None = None
    max_abs_omega: float | None = None
    speed_limits: list[float] | None = None
    turn_rate_limit: float | None = None
    speed_violations: int = 0
    turn_rate_violations: int = 0


@dataclass
class SafetyVerdict:
    """Whether the run was safe, and the numbers that say so.

    Attributes
    ----------
    collisions : int
        Steps at which two bodies, or a body and an obstacle, overlapped.
    min_pair_distance_m : float or None
        Centre distance of the closest pair (m): the pair of the smallest gap (centre distance
        minus the sum of their radii); None with fewer than two robots.
    min_pair : dict or None
        ``{"robots": [a, b], "time_s", "gap_m"}`` of that pair (first time it was closest).
    min_obstacle_clearance_m : float or None
        Smallest clearance of any body to any obstacle (m); None without obstacles.
    min_obstacle : dict or None
        ``{"robot", "obstacle" (index), "time_s"}`` of it.
    first_collision : dict or None
        ``{"robots": [a, b]}`` or ``{"robots": [a], "obstacle": index}``, with ``time_s`` and
        ``overlap_m`` (how deep, m), of the first step that had a collision (its deepest).
    robot_pairs_overlapping : int
        Robot-pair-steps that overlapped (a pair counted once per step).
    obstacle_contacts : int
        Robot-obstacle-steps that overlapped.
    limit_violations : dict
        ``{"speed": robot-steps, "turn_rate": robot-steps}`` over a limit.
    first_limit_violation : dict or None
        ``{"robot", "kind", "value", "limit", "time_s"}`` of the first one.
    worst_limit_violations : dict
        ``{"speed": {...} or None, "turn_rate": {...} or None}``: of each kind, the one
        furthest beyond its limit, as ``first_limit_violation`` with ``excess`` (m/s, rad/s;
        the first robot and step of a tie).
    robots : dict of str to RobotSafety
    obstacles : list of str
        The obstacles' labels (``obstacles[0] (circle)``), by index.
    steps : int
        Steps judged.
    """

    collisions: int = 0
    min_pair_distance_m: float | None = None
    min_pair: dict | None = None
    min_obstacle_clearance_m: float | None = None
    min_obstacle: dict | None = None
    first_collision: dict | None = None
    robot_pairs_overlapping: int = 0
    obstacle_contacts: int = 0
    limit_violations: dict = field(default_factory=lambda: {"speed": 0, "turn_rate": 0})
    first_limit_violation: dict | None = None
    worst_limit_violations: dict = field(default_factory=lambda: {"speed": None, "turn_rate": None})
    robots: dict[str, RobotSafety] = field(default_factory=dict)
    obstacles: list[str] = field(default_factory=list)
    steps: int = 0

    @property
    def safe(self) -> bool:
        """No collision and no limit violation."""
        return self.collisions == 0 and not any(self.limit_violations.values())

    def to_json(self) -> dict:
        """``{"safe", "collisions", "min_pair_distance_m", "min_pair",
        "min_obstacle_clearance_m", "limit_violations", "robots": {NAME: {...}}, ...}``."""
        return {
            "safe": self.safe,
            "collisions": self.collisions,
            "min_pair_distance_m": self.min_pair_distance_m,
            "min_pair": self.min_pair,
            "min_obstacle_clearance_m": self.min_obstacle_clearance_m,
            "min_obstacle": self.min_obstacle,
            "first_collision": self.first_collision,
            "robot_pairs_overlapping": self.robot_pairs_overlapping,
            "obstacle_contacts": self.obstacle_contacts,
            "limit_violations": dict(self.limit_violations),
            "first_limit_violation": self.first_limit_violation,
            "worst_limit_violations": dict(self.worst_limit_violations),
            "robots": {name: dict(vars(r)) for name, r in self.robots.items()},
            "obstacles": list(self.obstacles),
            "steps": self.steps,
            "tolerances": {
                "speed_mps": SPEED_TOLERANCE,
                "turn_rate_radps": TURN_RATE_TOLERANCE,
            },
        }

    @classmethod
    def from_json(cls, data: dict) -> SafetyVerdict:
        """The verdict :meth:`to_json` wrote."""
        return cls(
            collisions=int(data["collisions"]),
            min_pair_distance_m=data.get("min_pair_distance_m"),
            min_pair=data.get("min_pair"),
            min_obstacle_clearance_m=data.get("min_obstacle_clearance_m"),
            min_obstacle=data.get("min_obstacle"),
            first_collision=data.get("first_collision"),
            robot_pairs_overlapping=int(data.get("robot_pairs_overlapping", 0)),
            obstacle_contacts=int(data.get("obstacle_contacts", 0)),
            limit_violations=dict(data.get("limit_violations", {"speed": 0, "turn_rate": 0})),
            first_limit_violation=data.get("first_limit_violation"),
            worst_limit_violations=dict(
                data.get("worst_limit_violations", {"speed": None, "turn_rate": None})
            ),
            robots={name: RobotSafety(**r) for name, r in data.get("robots", {}).items()},
            obstacles=list(data.get("obstacles", [])),
            steps=int(data.get("steps", 0)),
        )

    def line(self) -> str:
        """One line for a person: ``no collision; closest pair a-b 0.41 m at t = 3.20 s``
        or ``COLLISION: a and b overlap at t = 2.95 s, 4 steps``, then the smallest obstacle
        clearance and the limits."""
        parts = [self._collision_part()]
        if self.min_obstacle_clearance_m is not None and self.min_obstacle is not None:
            o = self.min_obstacle
            parts.append(
                f"smallest obstacle clearance {self.min_obstacle_clearance_m:.2f} m "
                f"({o['robot']} to {self.obstacles[o['obstacle']]} at t = {o['time_s']:.2f} s)"
            )
        parts.append(self._limits_part())
        return "; ".join(p for p in parts if p)

    def _collision_part(self) -> str:
        closest = ""
        if self.min_pair is not None and self.min_pair_distance_m is not None:
            a, b = self.min_pair["robots"]
            closest = (
                f"closest pair {a}-{b} {self.min_pair_distance_m:.2f} m at "
                f"t = {self.min_pair['time_s']:.2f} s"
            )
        if self.collisions == 0:
            return "no collision" + (f"; {closest}" if closest else "")
        first = self.first_collision or {}
        robots = list(first.get("robots", []))
        if "obstacle" in first:
            robots.append(self.obstacles[first["obstacle"]])
        steps = "1 step" if self.collisions == 1 else f"{self.collisions} steps"
        text = f"COLLISION: {' and '.join(robots)} overlap at t = {first.get('time_s', 0):.2f} s"
        text += f", {steps}"
        counts = []
        if self.robot_pairs_overlapping:
            counts.append(f"{self.robot_pairs_overlapping} pair-steps of robots")
        if self.obstacle_contacts:
            counts.append(f"{self.obstacle_contacts} robot-steps in obstacles")
        text += f" ({', '.join(counts)})" if counts else ""
        return text + (f"; {closest}" if closest else "")

    def _limits_part(self) -> str:
        judged = [r for r in self.robots.values() if r.speed_limits or r.turn_rate_limit]
        if not judged:
            return ""
        speed, turn = self.limit_violations["speed"], self.limit_violations["turn_rate"]
        if not speed and not turn:
            return "speeds and turn rates within their limits"
        counts = []
        if speed:
            counts.append(f"speed at {speed} robot-step{'s' if speed != 1 else ''}")
        if turn:
            counts.append(f"turn rate at {turn} robot-step{'s' if turn != 1 else ''}")
        text = f"LIMIT exceeded: {' and '.join(counts)}"
        first = self.first_limit_violation
        if first is not None:
            unit = "m/s" if first["kind"] == "speed" else "rad/s"
            text += (
                f" (first {first['robot']} {first['kind'].replace('_', ' ')} "
                f"{first['value']:.2f} {unit} against {first['limit']:g} at "
                f"t = {first['time_s']:.2f} s"
            )
            worst = [
                w
                for w in self.worst_limit_violations.values()
                if w is not None
                and (w["robot"], w["time_s"], w["kind"])
                != (first["robot"], first["time_s"], first["kind"])
            ]
            for w in worst:
                unit = "m/s" if w["kind"] == "speed" else "rad/s"
                text += (
                    f"; worst {w['robot']} {w['kind'].replace('_', ' ')} {w['value']:.2f} "
                    f"{unit} against {w['limit']:g} at t = {w['time_s']:.2f} s"
                )
            text += ")"
        return text + "; why and what to change: docs/SAFETY.md (soft rows, safety.max_penalty)"


class SafetyTracker:
    """Judges a run's safety step by step, in memory independent of the number of steps.

    Parameters
    ----------
    bodies : sequence of Body
        Every robot, in the order of the positions given to :meth:`add`.
    obstacles : sequence of Obstacle
    """

    def __init__(self, bodies: Sequence[Body], obstacles: Sequence[Obstacle] = ()) -> None:
        self.bodies = tuple(bodies)
        self.obstacles = tuple(obstacles)
        self.names = [b.name for b in self.bodies]
        n = len(self.bodies)
        self.radius = np.array([b.radius for b in self.bodies], dtype=float)
        self.speed_lo = np.array(
            [-math.inf if b.speed_limits is None else b.speed_limits[0] for b in self.bodies]
        )
        self.speed_hi = np.array(
            [math.inf if b.speed_limits is None else b.speed_limits[1] for b in self.bodies]
        )
        self.turn_limit = np.array(
            [math.inf if b.turn_rate_limit is None else b.turn_rate_limit for b in self.bodies]
        )
        # what over_limits compares with, the tolerances added once (inf stays inf)
        self._beyond = (
            self.speed_lo - SPEED_TOLERANCE,
            self.speed_hi + SPEED_TOLERANCE,
            self.turn_limit + TURN_RATE_TOLERANCE,
        )
        self._collision_steps = np.zeros(n, dtype=np.int64)
        self._nearest_d = np.full(n, math.inf)
        self._nearest = np.full(n, -1, dtype=np.int64)
        self._clearance = np.full(n, math.inf)
        self._speed_min = np.full(n, math.inf)
        self._speed_max = np.full(n, -math.inf)
        self._omega_max = np.full(n, -math.inf)
        self._speed_viol = np.zeros(n, dtype=np.int64)
        self._turn_viol = np.zeros(n, dtype=np.int64)
        self.verdict_so_far = SafetyVerdict(obstacles=[o.label(i) for i, o in enumerate(obstacles)])
        self._min_gap = math.inf

    def add_step(self, time_s: float, state: np.ndarray) -> None:
        """One step: ``state`` shape (n, 5) (x, y, psi, u, omega per robot, in body order)."""
        state = np.asarray(state, dtype=float)
        self.add(np.array([time_s]), state[None, :, :2], state[None, :, 3], state[None, :, 4])

    def add(self, time_s: np.ndarray, xy: np.ndarray, speed: np.ndarray, omega: np.ndarray) -> None:
        """A block of consecutive steps, in time order.

        Parameters
        ----------
        time_s : np.ndarray
            Shape (k,), s.
        xy : np.ndarray
            Shape (k, n, 2): positions (m), robots in body order.
        speed, omega : np.ndarray
            Shape (k, n): forward speed (m/s) and turn rate (rad/s).
        """
        time_s = np.asarray(time_s, dtype=float)
        k = time_s.shape[0]
        if k == 0:
            return
        n = len(self.bodies)
        v = self.verdict_so_far
        v.steps += k
        colliding = np.zeros((k, n), dtype=bool)
        step_collides = np.zeros(k, dtype=bool)
        first: tuple[float, int, dict] | None = None  # (depth, step, what)
        if n >= 2:
            first = self._pairs(time_s, xy, colliding, step_collides)
        if self.obstacles and n:
            found = self._obstacles(time_s, xy, colliding, step_collides)
            if found is not None and (first is None or found[1] < first[1]):
                first = found
        if v.first_collision is None and first is not None:
            v.first_collision = first[2]
        if step_collides.any():  # (no step of most blocks collides: nothing to count)
            v.collisions += int(step_collides.sum())
            self._collision_steps += colliding.sum(axis=0)
        self._limits(time_s, np.asarray(speed, dtype=float), np.asarray(omega, dtype=float))

    # -- pairs ----------------------------------------------------------------------------

    def _pairs(
        self, time_s: np.ndarray, xy: np.ndarray, colliding: np.ndarray, step_collides: np.ndarray
    ) -> tuple[float, int, dict] | None:
        """Closest pair, nearest neighbours and overlaps of robots; the first overlap."""
        first = None
        # (one step, as a run adds them: the search its log's contacts share; a block, as
        # the log's reader adds them: no other tracker judges its steps)
        search = self._step_pairs if xy.shape[0] == 1 else self._step_pairs_of
        steps = (search(xy[s]) for s in range(xy.shape[0]))
        for s, (nearest_d, nearest, i, j, gap) in enumerate(steps):
            better = nearest_d < self._nearest_d - TIE_M
            np.copyto(self._nearest_d, nearest_d, where=better)
            np.copyto(self._nearest, nearest, where=better)
            if gap.size == 0:
                continue
            least = gap.min()
            m = int(_first_least(gap, least=least))  # (its least kept for the overlaps)
            if gap[m] < self._min_gap - TIE_M:
                self._min_gap = float(gap[m])
                a, b = int(i[m]), int(j[m])
                v = self.verdict_so_far
                v.min_pair_distance_m = float(gap[m] + self.radius[a] + self.radius[b])
                v.min_pair = {
                    "robots": [self.names[a], self.names[b]],
                    "time_s": float(time_s[s]),
                    "gap_m": float(gap[m]),
                }
            if least < 0.0:  # (some pair overlaps)
                over = gap < 0.0
                step_collides[s] = True
                colliding[s, i[over]] = True
                colliding[s, j[over]] = True
                self.verdict_so_far.robot_pairs_overlapping += int(over.sum())
                if first is None:
                    a, b = int(i[m]), int(j[m])
                    first = (
                        float(gap[m]),
                        s,
                        {
                            "robots": [self.names[a], self.names[b]],
                            "time_s": float(time_s[s]),
                            "overlap_m": float(-gap[m]),
                        },
                    )
        return first

    def _step_pairs(self, xy: np.ndarray) -> tuple:
        """One step's ``proximity.closest_pairs``: each robot's nearest centre distance and
        neighbour, then only the pairs close enough to overlap or to hold the smallest gap,
        with their gaps. The same positions and radii as the last call's, of any tracker (a
        step's verdict and its log's contacts judge the same step with a tracker each),
        give the last call's answer (its arrays: read them only). The same means the same
        bytes (robots in the same order, NaN for NaN): cheaper to compare than
        ``np.array_equal(..., equal_nan=True)``, which took 16 us a call at 100 robots."""
        xy = np.ascontiguousarray(xy, dtype=float)
        key = (self.radius.tobytes(), xy.tobytes())
        last = _LAST_PAIRS[0]
        if last is not None and last[0] == key[0] and last[1] == key[1]:
            return last[2]
        pairs = self._step_pairs_of(xy)
        _LAST_PAIRS[0] = (*key, pairs)
        return pairs

    def _step_pairs_of(self, xy: np.ndarray) -> tuple:
        """:meth:`_step_pairs`, computed."""
        return closest_pairs(np.ascontiguousarray(xy, dtype=float), self.radius, TIE_M)

    def contacts(
        self, time_s: float, xy: np.ndarray
    ) -> tuple[list[tuple[int, int, float]], list[tuple[int, int, float]]]:
        """The overlaps of one step, without adding it: ``(robot pairs [(i, j, gap m)],
        robots in obstacles [(i, obstacle index, clearance m)])``, ``xy`` shape (n, 2)."""
        xy = np.asarray(xy, dtype=float)
        pairs: list[tuple[int, int, float]] = []
        if len(self.bodies) >= 2:
            _, _, i, j, gap = self._step_pairs(xy)
            over = np.flatnonzero(gap < 0.0)
            pairs = [(int(i[m]), int(j[m]), float(gap[m])) for m in over]
        inside: list[tuple[int, int, float]] = []
        if self.obstacles and len(self.bodies):
            t = np.array([time_s], dtype=float)
            for o, obstacle in enumerate(self.obstacles):
                clear = signed_distance(obstacle, xy[None], t)[0] - self.radius
                inside += [(int(r), o, float(clear[r])) for r in np.flatnonzero(clear < 0.0)]
        return pairs, inside

    def over_limits(self, speed: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which robots of one step are over a speed limit and over the turn-rate limit
        (bool arrays, shape (n,)), beyond the tolerances."""
        # (a comparison with NaN is False and warns of nothing: no errstate, 2 us a call)
        below, above, turning = self._beyond
        fast = (speed < below) | (speed > above)
        turn = np.abs(omega) > turning
        return fast, turn

    # -- obstacles ------------------------------------------------------------------------

    def _obstacles(
        self, time_s: np.ndarray, xy: np.ndarray, colliding: np.ndarray, step_collides: np.ndarray
    ) -> tuple[float, int, dict] | None:
        clear = (
            np.stack([signed_distance(o, xy, time_s) for o in self.obstacles], axis=-1)
            - self.radius[None, :, None]
        )  # (k, n, m)
        clear = np.where(np.isnan(clear), math.inf, clear)
        inside = clear < 0.0
        v = self.verdict_so_far
        v.obstacle_contacts += int(inside.sum())
        any_inside = inside.any(axis=2)
        colliding |= any_inside
        step_collides |= any_inside.any(axis=1)
        per_robot = clear.min(axis=2)  # (k, n)
        self._clearance = np.minimum(self._clearance, per_robot.min(axis=0))
        flat = int(_first_least(clear))
        s, r, o = np.unravel_index(flat, clear.shape)
        value = float(clear[s, r, o])
        if v.min_obstacle_clearance_m is None or value < v.min_obstacle_clearance_m - TIE_M:
            v.min_obstacle_clearance_m = value
            v.min_obstacle = {
                "robot": self.names[int(r)],
                "obstacle": int(o),
                "time_s": float(time_s[s]),
            }
        if not any_inside.any():
            return None
        s = int(np.argmax(any_inside.any(axis=1)))
        r, o = np.unravel_index(int(_first_least(clear[s])), clear[s].shape)
        return (
            float(clear[s, r, o]),
            s,
            {
                "robots": [self.names[int(r)]],
                "obstacle": int(o),
                "time_s": float(time_s[s]),
                "overlap_m": float(-clear[s, r, o]),
            },
        )

    # -- limits ---------------------------------------------------------------------------

    def _limits(self, time_s: np.ndarray, speed: np.ndarray, omega: np.ndarray) -> None:
        # (fmin/fmax skip NaN, as nanmin/nanmax do, without their Python-level work: a
        # robot whose values are all NaN keeps what it had)
        # (one step, as a run adds them: its row, no reduction)
        one = speed.shape[0] == 1
        np.fmin(
            self._speed_min, speed[0] if one else np.fmin.reduce(speed, axis=0), out=self._speed_min
        )
        np.fmax(
            self._speed_max, speed[0] if one else np.fmax.reduce(speed, axis=0), out=self._speed_max
        )
        turning = np.abs(omega[0]) if one else np.fmax.reduce(np.abs(omega), axis=0)
        np.fmax(self._omega_max, turning, out=self._omega_max)
        over_speed, turn = self.over_limits(speed, omega)
        if not (over_speed.any() or turn.any()):  # (the common case: nothing to count)
            return
        self._speed_viol += over_speed.sum(axis=0)
        self._turn_viol += turn.sum(axis=0)
        v = self.verdict_so_far
        v.limit_violations["speed"] += int(over_speed.sum())
        v.limit_violations["turn_rate"] += int(turn.sum())
        with np.errstate(invalid="ignore"):
            below = self.speed_lo - speed
            excess = {
                "speed": np.where(over_speed, np.fmax(speed - self.speed_hi, below), -math.inf),
                "turn_rate": np.where(turn, np.abs(omega) - self.turn_limit, -math.inf),
            }
        for kind, beyond in excess.items():
            worst = v.worst_limit_violations.get(kind)
            s, r = np.unravel_index(int(_first_most(beyond)), beyond.shape)
            if beyond[s, r] == -math.inf or (
                worst is not None and beyond[s, r] <= worst["excess"] + TIE_M
            ):
                continue
            value = float(speed[s, r]) if kind == "speed" else float(abs(omega[s, r]))
            if kind == "speed":
                limit = float(self.speed_hi[r] if value > self.speed_hi[r] else self.speed_lo[r])
            else:
                limit = float(self.turn_limit[r])
            v.worst_limit_violations[kind] = {
                "robot": self.names[int(r)],
                "kind": kind,
                "value": value,
                "limit": limit,
                "time_s": float(time_s[s]),
                "excess": float(beyond[s, r]),
            }
        if v.first_limit_violation is not None:
            return
        s = int(np.argmax((over_speed | turn).any(axis=1)))
        r = int(np.argmax(over_speed[s] | turn[s]))
        if over_speed[s, r]:
            value = float(speed[s, r])
            limit = float(self.speed_hi[r] if value > self.speed_hi[r] else self.speed_lo[r])
            kind = "speed"
        else:
            value, limit, kind = float(abs(omega[s, r])), float(self.turn_limit[r]), "turn_rate"
        v.first_limit_violation = {
            "robot": self.names[r],
            "kind": kind,
            "value": value,
            "limit": limit,
            "time_s": float(time_s[s]),
        }

    # -- the verdict ----------------------------------------------------------------------

    def verdict(self) -> SafetyVerdict:
        """The verdict of the steps added so far."""
        v = self.verdict_so_far
        robots = {}
        for r, body in enumerate(self.bodies):
            near = int(self._nearest[r])
            seen = math.isfinite(self._speed_min[r])
            robots[body.name] = RobotSafety(
                radius_m=float(body.radius),
                collision_steps=int(self._collision_steps[r]),
                min_distance_m=_finite(self._nearest_d[r]),
                nearest=self.names[near]
                if near >= 0 and math.isfinite(self._nearest_d[r])
                else None,
                min_obstacle_clearance_m=_finite(self._clearance[r]) if self.obstacles else None,
                speed=[float(self._speed_min[r]), float(self._speed_max[r])] if seen else None,
                max_abs_omega=_finite(self._omega_max[r]),
                speed_limits=None if body.speed_limits is None else list(body.speed_limits),
                turn_rate_limit=body.turn_rate_limit,
                speed_violations=int(self._speed_viol[r]),
                turn_rate_violations=int(self._turn_viol[r]),
            )
        return SafetyVerdict(
            collisions=v.collisions,
            min_pair_distance_m=v.min_pair_distance_m,
            min_pair=None if v.min_pair is None else dict(v.min_pair),
            min_obstacle_clearance_m=v.min_obstacle_clearance_m,
            min_obstacle=None if v.min_obstacle is None else dict(v.min_obstacle),
            first_collision=None if v.first_collision is None else dict(v.first_collision),
            robot_pairs_overlapping=v.robot_pairs_overlapping,
            obstacle_contacts=v.obstacle_contacts,
            limit_violations=dict(v.limit_violations),
            first_limit_violation=(
                None if v.first_limit_violation is None else dict(v.first_limit_violation)
            ),
            worst_limit_violations={
                kind: None if w is None else dict(w) for kind, w in v.worst_limit_violations.items()
            },
            robots=robots,
            obstacles=list(v.obstacles),
            steps=v.steps,
        )


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def bodies(info: Any) -> list[Body]:
    """The bodies of a run's robots (``RunInfo.robots``, or a scenario's ``robots``:
    ``radius``, ``speed_limits``, ``turn_rate_limit``), in its order."""
    return [
        Body(
            r.name,
            float(getattr(r, "radius", DEFAULT_RADIUS_M)),
            getattr(r, "speed_limits", None),
            getattr(r, "turn_rate_limit", None),
        )
        for r in info.robots
    ]


def verdict_lines(formation: dict | None, safety: dict | None, end_s: float) -> list[str]:
    """The lines ``formcli run`` and ``inspect`` print for a summary's ``formation`` and
    ``safety`` (either None when the summary has none): the formation line, which reads
    ``formation reached`` only for a safe run that never broke its formation after it first
    settled (``FormationVerdict.line``), then the safety line (:meth:`SafetyVerdict.line`)."""
    from formcli.verdict import FormationVerdict

    judged = None if safety is None else SafetyVerdict.from_json(safety)
    lines = []
    if formation is not None:
        verdict = FormationVerdict.from_json(formation, end_s)
        lines.append(verdict.line(safe=judged is None or judged.safe))
    if judged is not None:
        lines.append(judged.line())
    return lines


def unsafe(summary: dict) -> bool:
    """Whether a summary's safety verdict says the run was not safe (False without one)."""
    safety = summary.get("safety")
    return safety is not None and not safety["safe"]
