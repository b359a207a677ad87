"""Warnings before a run where a scenario asks for what its robots cannot do safely.

Each is doubtful, not wrong (``formcli validate`` and ``run`` print them and go on, exit 0),
located at the field to change (docs/SAFETY.md):

- two robots of one formation whose slots are closer than the sum of their bodies' radii;
- two robots that start overlapping (their initial positions closer than the sum of their
  radii): the run's safety verdict counts a collision from its first step;
- a formation wider than twice a waypoint path's ``turn_radius`` (its inner robots must stop
  or reverse on the arcs), or longer than the ``turn_radius`` at a corner of at least
  ``SHARP_CORNER_DEG``: the robots behind the leader swing outward there;
- a root leader that starts more than ``FAR_START_M`` from the start of its path;
- an obstacle at the start of a robot's path (its reference or slot at t = 0). An obstacle
  further along a path is what the avoidance is for (docs/SAFETY.md), not a warning.

(A root leader's reference faster than its robot's speed limit is an error, not a warning:
``checks.root_reference_issues``.)
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from formcli.scenario.checks import Issue, Loc, _num

if TYPE_CHECKING:
    from formcli.scenario.models import Scenario

FAR_START_M = 1.0
"""A root leader starting farther than this from its path's start (m) is warned about."""

SHARP_CORNER_DEG = 30.0
"""A waypoint corner turning at least this much (deg) swings a formation's robots outward."""


def safety_warnings(scenario: Scenario) -> list[Issue]:
    """Every safety warning of a validated scenario, as ``(location, message)``."""
    slots = _start_slots(scenario)
    issues = _slot_issues(scenario, slots)
    issues += _overlap_issues(scenario)
    issues += _corner_issues(scenario)
    issues += _start_issues(scenario)
    issues += _obstacle_issues(scenario, slots)
    return issues


def _reference_loc(scenario: Scenario, root: str) -> Loc:
    index = next(i for i, r in enumerate(scenario.robots) if r.name == root)
    if scenario.robots[index].reference is not None:
        return ("robots", index, "reference")
    return ("leader_reference",)


def _groups(scenario: Scenario) -> dict[str, str]:
    """Each robot's root leader (its formation's)."""
    leader_of = {f.name: f.leader for f in scenario.formation.followers}
    root_of = {}
    for robot in scenario.robots:
        name = robot.name
        while name in leader_of:
            name = leader_of[name]
        root_of[robot.name] = name
    return root_of


def _nominal_slots(scenario: Scenario) -> dict[str, tuple[float, float]]:
    """Every robot's place in its formation with its root at the origin heading along x:
    (forward, left) offsets (m)."""
    from formcli.model.formation import offset_angle

    convention = offset_angle(scenario.formation.convention)
    place: dict[str, tuple[float, float]] = {root: (0.0, 0.0) for root in scenario.roots}
    pending = list(scenario.formation.followers)
    while pending:
        left = []
        for f in pending:
            if f.leader not in place:
                left.append(f)
                continue
            x, y = place[f.leader]
            bearing = math.radians(f.angle_deg) + convention  # the slot heading is the root's
            place[f.name] = (x + f.distance * math.cos(bearing), y + f.distance * math.sin(bearing))
        if len(left) == len(pending):
            break
        pending = left
    return place


def _start_slots(scenario: Scenario) -> dict[str, tuple[float, float]]:
    """Where each robot's path starts: a root's reference at t = 0, a follower's slot about
    its leader's initial pose (m)."""
    import numpy as np

    from formcli.model.formation import desired_poses

    starts: dict[str, tuple[float, float]] = {}
    for root in scenario.roots:
        pose = scenario.reference_of(root).poses(np.zeros(1))[0]
        starts[root] = (float(pose[0]), float(pose[1]))
    robots = {r.name: r for r in scenario.robots}
    for f in scenario.formation.followers:
        leader = robots[f.leader].initial_state
        pose = np.array([[leader.x, leader.y, math.radians(leader.heading_deg)]])
        slot = desired_poses(
            pose, f.distance, math.radians(f.angle_deg), scenario.formation.convention
        )[0]
        starts[f.name] = (float(slot[0]), float(slot[1]))
    return starts


def _slot_issues(scenario: Scenario, starts: dict[str, tuple[float, float]]) -> list[Issue]:
    """Two robots of one formation whose slots overlap their bodies."""
    place = _nominal_slots(scenario)
    root_of = _groups(scenario)
    where = {f.name: j for j, f in enumerate(scenario.formation.followers)}
    robots = [r for r in scenario.robots if r.name in place]
    issues: list[Issue] = []
    for a_index, b_index in _close_pairs(robots, place):
        a, b = robots[a_index], robots[b_index]
        if root_of[a.name] != root_of[b.name]:
            continue
        (ax, ay), (bx, by) = place[a.name], place[b.name]
        gap = math.hypot(ax - bx, ay - by)
        reach = a.radius + b.radius
        if gap >= reach:
            continue
        later = b.name if b.name in where else a.name
        issues.append(
            (
                ("formation", "followers", where[later]),
                f"the slots of '{a.name}' and '{b.name}' are {gap:.3g} m apart, closer "
                f"than the sum of their bodies' radii ({_num(a.radius)} + {_num(b.radius)}"
                " m): they cannot both hold them without overlapping; move the slots "
                f"at least {_num(reach)} m apart",
            )
        )
    return issues


#: Up to this many robots every pair is measured; above, a k-d tree finds the close ones
#: (scipy costs ``validate`` and ``run`` a tenth of a second of imports).
ALL_PAIRS_UP_TO = 200


def _close_pairs(robots: list[Any], place: dict[str, tuple[float, float]]) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)``, ``i < j``, in order, of the robots whose slots in ``place`` are
    closer than the two largest radii together: the only pairs that can overlap, found with a
    k-d tree beyond :data:`ALL_PAIRS_UP_TO` robots (a fleet of 10,000 has 5e7 pairs)."""
    import numpy as np

    if len(robots) < 2:
        return []
    points = np.array([place[r.name] for r in robots], dtype=float)
    radii = sorted(r.radius for r in robots)
    reach = (radii[-1] + radii[-2]) * (1 + 1e-9)  # (a margin for the tree's rounding)
    if len(robots) <= ALL_PAIRS_UP_TO:
        i, j = np.triu_indices(len(robots), k=1)
        close = np.hypot(*(points[i] - points[j]).T) <= reach
        return list(zip(i[close].tolist(), j[close].tolist(), strict=True))
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(reach, output_type="ndarray")
    return sorted(map(tuple, pairs.tolist()))


def _overlap_issues(scenario: Scenario) -> list[Issue]:
    """Two robots whose bodies overlap at their initial positions."""
    robots = list(scenario.robots)
    start = {r.name: (r.initial_state.x, r.initial_state.y) for r in robots}
    issues: list[Issue] = []
    for a_index, b_index in _close_pairs(robots, start):
        a, b = robots[a_index], robots[b_index]
        gap = math.dist(start[a.name], start[b.name])
        reach = a.radius + b.radius
        if gap >= reach:
            continue
        issues.append(
            (
                ("robots", b_index, "initial_state"),
                f"robots '{a.name}' and '{b.name}' start {gap:.3g} m apart, closer than the "
                f"sum of their bodies' radii ({_num(a.radius)} + {_num(b.radius)} m): they "
                "overlap from the first step, which the safety verdict counts as a "
                f"collision; start them at least {_num(reach)} m apart",
            )
        )
    return issues


def _corner_issues(scenario: Scenario) -> list[Issue]:
    """A formation too wide for a waypoint path's arcs, or too long for its sharp corners."""
    from formcli.scenario.trajectory import Waypoints

    place = _nominal_slots(scenario)
    root_of = _groups(scenario)
    issues: list[Issue] = []
    for root in scenario.roots:
        reference = scenario.reference_of(root)
        members = [n for n, r in root_of.items() if r == root and n in place]
        if not isinstance(reference, Waypoints) or len(members) < 2:
            continue
        lateral = [place[n][1] for n in members]
        width = max(lateral) - min(lateral)
        # (trail followers keep to the path behind a corner: issue 21)
        followers = scenario.followers_by_name()
        rigid = [n for n in members if getattr(followers.get(n), "mode", "") != "trail"]
        length = max((math.hypot(*place[n]) for n in rigid), default=0.0)
        radius = reference.turn_radius
        loc = (*_reference_loc(scenario, root), "turn_radius")
        corner, turn = _sharpest_corner(reference.points)
        if radius > 0 and width > 2 * radius:
            issues.append(
                (
                    loc,
                    f"the formation of '{root}' is {width:.3g} m wide, more than twice the "
                    f"turn radius {_num(radius)} m: on every arc its inner robots must stop "
                    f"or reverse to keep their slots; raise turn_radius above "
                    f"{width / 2:.3g} m or narrow the formation",
                )
            )
        elif turn >= SHARP_CORNER_DEG and length > radius:
            issues.append(
                (
                    loc,
                    f"the path of '{root}' turns {turn:.0f} deg at points.{corner} with a "
                    f"turn radius of {_num(radius)} m, shorter than its formation's length, "
                    f"{length:.3g} m: the robots behind the leader swing outward at that "
                    "corner and leave their slots for a while; a turn_radius of at least "
                    f"{length:.3g} m keeps them closer",
                )
            )
    return issues


def _sharpest_corner(points: list[Any]) -> tuple[int, float]:
    """The waypoint (index) where the path turns most, and by how much (deg)."""
    best, turn = 0, 0.0
    for i in range(1, len(points) - 1):
        (x0, y0), (x1, y1), (x2, y2) = points[i - 1], points[i], points[i + 1]
        a = math.atan2(y1 - y0, x1 - x0)
        b = math.atan2(y2 - y1, x2 - x1)
        angle = abs(math.degrees(math.remainder(b - a, 2 * math.pi)))
        if angle > turn:
            best, turn = i, angle
    return best, turn


def _start_issues(scenario: Scenario) -> list[Issue]:
    """A root leader that starts far from its path."""
    import numpy as np

    issues: list[Issue] = []
    roots = set(scenario.roots)
    for i, robot in enumerate(scenario.robots):
        if robot.name not in roots:
            continue
        start = scenario.reference_of(robot.name).poses(np.zeros(1))[0]
        state = robot.initial_state
        off = math.hypot(state.x - start[0], state.y - start[1])
        if off > FAR_START_M:
            issues.append(
                (
                    ("robots", i, "initial_state"),
                    f"root leader '{robot.name}' starts {off:.3g} m from the start of its path "
                    f"([{start[0]:.3g}, {start[1]:.3g}]): it first has to catch up with its "
                    "reference, its formation with it, as fast as its limits let it; start "
                    "it on its path",
                )
            )
    return issues


def _obstacle_issues(scenario: Scenario, starts: dict[str, tuple[float, float]]) -> list[Issue]:
    """An obstacle on a robot's path start."""
    import numpy as np

    if not scenario.obstacles:
        return []
    issues: list[Issue] = []
    for j, obstacle in enumerate(scenario.obstacles):
        loc = ("obstacles", j)
        for robot in scenario.robots:
            x, y = starts[robot.name]
            d, _ = obstacle.distance_and_normal(np.array([[x, y]]), np.zeros(1))
            if d[0] < robot.radius:
                issues.append(
                    (
                        loc,
                        f"covers the start of '{robot.name}''s path ([{x:.3g}, {y:.3g}], its "
                        f"{'reference' if robot.name in scenario.roots else 'slot'} at t = 0): "
                        "its body cannot be there, so it starts off its path; move the "
                        "obstacle or the path",
                    )
                )
    return issues
