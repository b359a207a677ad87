"""Rules across the sections of a scenario, and the helpers every rule uses.

Each rule takes plain inputs (robot names, follower entries, limits, the reference...) and
returns ``(location, message)`` issues, so that it runs both on a validated scenario
(``models.Scenario``) and, when the file as a whole is not valid, on whatever parts of the raw
data are valid on their own (``load``): one problem never hides another. :func:`steps_to_run`
checks a command's ``--steps`` against the scenario (``run``, ``compare``).
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

from formcli.errors import RULE_ERROR, UserError, counted, did_you_mean

if TYPE_CHECKING:
    from formcli.scenario.models import MPC, Follower, Limits, Robot, Safety, Simulation

Loc = tuple[Hashable, ...]
Issue = tuple[Loc, str]


def _raise(title: str, issues: list[Issue]) -> None:
    """Raise every issue at once as a ``ValidationError`` (one line error per field)."""
    if not issues:
        return
    details = [
        InitErrorDetails(
            type=PydanticCustomError(RULE_ERROR, "{message}", {"message": message}),
            loc=loc,
            input=None,
        )
        for loc, message in issues
    ]
    raise ValidationError.from_exception_data(title, details)


def _num(value: float) -> str:
    return f"{value:g}"


TORQUES = ("right", "left")
POSE = ("x", "y", "psi")


def _listing(names: set[str], most: int = 8) -> str:
    """``robots: a, b, c`` (sorted; the first ``most`` and a count of the others)."""
    ordered = sorted(names)
    shown = ", ".join(ordered[:most])
    more = len(ordered) - most
    return f"robots: {shown}" + (f" and {more} more" if more > 0 else "")


def graph_issues(
    robot_names: list[str], formation: list[Follower], own_reference: list[bool] | None = None
) -> list[Issue]:
    """Unique names, followers that are robots with a leader that is one, no cycles, at least
    one root leader, and at most one root leader tracking ``leader_reference`` (the others
    need their own ``robots[].reference``; ``own_reference[i]``: robot i has one)."""
    issues: list[Issue] = []
    first: dict[str, int] = {}
    for i, name in enumerate(robot_names):
        if name in first:
            issues.append(
                (
                    ("robots", i, "name"),
                    f"robot names must be unique: '{name}' is also robots.{first[name]}.name",
                )
            )
        else:
            first[name] = i
    names = set(first)
    followers: dict[str, int] = {}
    for j, f in enumerate(formation):
        where = ("formation", "followers", j)
        if f.name not in names:
            issues.append(
                (
                    (*where, "name"),
                    f"follower '{f.name}' is not one of the robots ({_listing(names)})",
                )
            )
        elif f.name in followers:
            issues.append(
                (
                    (*where, "name"),
                    f"'{f.name}' is listed twice as a follower (also formation.followers."
                    f"{followers[f.name]}); a robot follows one leader",
                )
            )
        else:
            followers[f.name] = j
        if f.leader not in names:
            issues.append(
                (
                    (*where, "leader"),
                    f"follower '{f.name}' follows '{f.leader}', which is not a robot"
                    f"{did_you_mean(f.leader, names)} ({_listing(names)})",
                )
            )
    leader_of = {
        f.name: f.leader
        for j, f in enumerate(formation)
        if followers.get(f.name) == j and f.leader in names
    }
    reported: set[str] = set()
    for name, j in followers.items():
        chain = [name]
        current = name
        while current in leader_of and current not in reported:
            current = leader_of[current]
            if current in chain:
                loop = chain[chain.index(current) :] + [current]
                reported.update(loop)
                issues.append(
                    (
                        ("formation", "followers", j, "leader"),
                        "the leader chain loops back on itself: "
                        + " -> ".join(f"'{n}'" for n in loop)
                        + "; every chain must end at the root leader",
                    )
                )
                break
            chain.append(current)
    roots = [i for i, n in enumerate(robot_names) if n not in followers and first[n] == i]
    if not roots and robot_names:  # an empty robots list is reported on its own
        issues.append(
            (
                ("formation", "followers"),
                "at least one robot must be a root leader (not listed as a follower); found 0",
            )
        )
    own = own_reference or [False] * len(robot_names)
    shared = [i for i in roots if not own[i]]
    for i in shared[1:]:
        issues.append(
            (
                ("robots", i, "name"),
                "at most one root leader (a robot not listed as a follower) may track "
                f"leader_reference, or they drive the same path; found {len(shared)}: "
                f"{', '.join(robot_names[k] for k in shared)}. Add '{robot_names[i]}' to "
                "formation.followers with its leader, distance and angle_deg, or give it "
                "its own robots[].reference",
            )
        )
    for i, name in enumerate(robot_names):
        if own[i] and name in followers:
            issues.append(
                (
                    ("robots", i, "reference"),
                    f"'{name}' follows a leader (formation.followers.{followers[name]}), so "
                    "it tracks its slot, not a reference of its own; remove robots."
                    f"{i}.reference, or remove '{name}' from formation.followers",
                )
            )
    return issues


def torque_issues(torques: list[tuple[float, float]], limits: Limits) -> list[Issue]:
    """Every robot's initial torques inside the torque limits."""
    if limits.issues("torque_limits", TORQUES):
        return []
    lo, hi = limits.arrays(2, "torque_limits")
    issues: list[Issue] = []
    for i, torque in enumerate(torques):
        for j, tau in enumerate(torque):
            if not lo[j] <= tau <= hi[j]:
                issues.append(
                    (
                        ("robots", i, "initial_torque", j),
                        f"must be inside mpc.torque_limits [{_num(lo[j])}, {_num(hi[j])}] N·m "
                        f"({TORQUES[j]} wheel; found {_num(tau)})",
                    )
                )
    return issues


def reference_issues(reference: Any, simulation: Simulation, horizon: int) -> list[Issue]:
    """Finite reference poses at every time the run and its horizon look at."""
    import numpy as np

    last = simulation.steps + horizon  # the horizon looks past the last step
    if last <= 100_000:
        k = np.arange(last + 1)
    else:
        k = np.unique(np.linspace(0, last, 100_001).round())
    with np.errstate(all="ignore"):
        poses = reference.poses(k * simulation.dt)
    bad = ~np.all(np.isfinite(poses), axis=1)
    if not np.any(bad):
        return []
    t = float(k[np.argmax(bad)] * simulation.dt)
    return [
        (
            ("leader_reference",),
            f"the reference pose is not a finite number at t = {t:g} s (the run and its "
            f"horizon reach {last * simulation.dt:g} s); reduce its parameters or the duration",
        )
    ]


# --------------------------------------------------------- bodies, limits, obstacles

DEFAULT_RADIUS = 0.1
"""Body radius of the default robot (m): its wheels (radius 0.05 m) sit 0.05 m from its
centre, so a disc of 0.1 m covers them."""

DEFAULT_SPEED_LIMITS = (-0.2, 2.0)
"""Forward speed limits of the default robot (m/s): slow reversing, twice the shipped
scenarios' 1 m/s cruise."""

DEFAULT_TURN_RATE_LIMIT = 1.0
"""|turn rate| limit of the default robot (rad/s); the paper's robots turn at most ~0.03."""

DEFAULT_MARGIN = 0.1
"""Clearance kept beyond the bodies (m): twice the 0.05 m that issue 20's goals count as
safe, so that a plan keeping it exactly (rows active) still leaves room for the prediction's
linearisation and for neighbours that re-plan."""

DEFAULT_PENALTY = 1e5
"""L1 weight of the safety rows' slack (docs/SAFETY.md: how large it must be)."""

DEFAULT_PENALTY_RANGE = 100.0
"""``safety.max_penalty`` when not given, as a multiple of ``safety.penalty``: 1e7 by
default, which kept an 8 x 8 grid whose slots sit 14 m behind their leaders within its limits
(1e5 alone let a robot reverse at -1.2 m/s), while 1e8 made the SDN miss its tolerance."""

PENALTY_STEP = 10.0
"""Factor by which the penalty of a QP whose plan uses a safety slack is raised at a time."""

DEFAULT_MAX_NEIGHBOURS = 6
"""Most neighbours with separation rows in one robot's QP."""

DEFAULT_LOOKAHEAD_S = 2.0
"""How far ahead (s) the separation and obstacle rows look."""


def root_reference_issues(
    robots: list[Robot], formation: list[Follower], leader_reference: Any, simulation: Simulation
) -> list[Issue]:
    """Every root leader's reference no faster than its robot's top speed; finite poses of
    every root's own reference."""
    from formcli.scenario.trajectory import Goal, peak_speed

    followers = {f.name for f in formation}
    issues: list[Issue] = []
    for i, robot in enumerate(robots):
        if robot.name in followers:
            continue
        own = robot.reference
        reference = leader_reference if own is None else own
        where: Loc = ("leader_reference",) if own is None else ("robots", i, "reference")
        if isinstance(reference, Goal) and reference.start is None:
            start = robot.initial_state
            reference = reference.from_start((start.x, start.y))
        if own is not None:
            issues += [
                (where, message) for _, message in reference_issues(reference, simulation, 0)
            ]
        peak, at = peak_speed(reference, simulation.duration, simulation.dt)
        top = robot.speed_limits[1]
        if peak > top * (1 + 1e-9):
            issues.append(
                (
                    where,
                    f"asks root leader '{robot.name}' for {peak:.3g} m/s (at t = {at:g} s), "
                    f"faster than its speed limit robots.{i}.speed_limits max = {_num(top)} "
                    "m/s; slow the reference down or raise the limit",
                )
            )
    return issues


def obstacle_issues(robots: list[Robot], obstacles: list[Any]) -> list[Issue]:
    """No robot's body starts overlapping an obstacle (moving ones at t = 0)."""
    import numpy as np

    if not obstacles or not robots:
        return []
    points = np.array([[r.initial_state.x, r.initial_state.y] for r in robots], dtype=float)
    radii = np.array([r.radius for r in robots])
    issues: list[Issue] = []
    for j, obstacle in enumerate(obstacles):
        distance, _ = obstacle.distance_and_normal(points, np.zeros(len(robots)))
        for i in np.flatnonzero(distance < radii):
            robot = robots[i]
            inside = "inside" if distance[i] < 0 else f"{distance[i]:.3g} m from"
            issues.append(
                (
                    ("robots", int(i), "initial_state"),
                    f"robot '{robot.name}' starts {inside} obstacles.{j} ({obstacle.type}), "
                    f"closer than its radius {_num(robot.radius)} m; move it out",
                )
            )
    return issues


# ------------------------------------------------------ the default horizon follows dt

DEFAULT_HORIZON_S = 3.0
"""Look-ahead of the default controller (s): ``mpc.horizon`` unset is this many seconds of
steps of ``simulation.dt`` (60 at 0.05 s, the dt it was tuned at; docs/FORMATIONS.md)."""

DEFAULT_MOVES = 6
"""Moves (``mpc.control_horizon``) of the default controller when unset, at most N."""

MIN_HORIZON_STEPS = 3
"""Fewest steps a horizon needs to steer a robot sideways: a torque changes the turn rate of
the next step, the heading of the one after and the cross-track position of the third
(forward Euler), so a shorter prediction sees no effect of any torque on it."""


def default_horizon(dt: float) -> int:
    """``mpc.horizon`` when the file does not set it: :data:`DEFAULT_HORIZON_S` in steps of
    ``dt`` (s), rounded half up (at least 1)."""
    return max(1, math.floor(DEFAULT_HORIZON_S / dt + 0.5))


def _finest_dt(steps: int) -> float:
    """The dt (s) whose default horizon is exactly ``steps`` steps (any shorter dt has more)."""
    return DEFAULT_HORIZON_S / steps


def horizon_issues(horizon: int | None, control_horizon: int | None, dt: float) -> list[Issue]:
    """An unset horizon (``horizon`` None) too short in steps at ``dt`` (s) to steer, or
    shorter than a ``control_horizon`` that is set. A horizon set in the file is checked by
    its own field rules, in steps, whatever dt."""
    if horizon is not None:
        return []
    steps = default_horizon(dt)
    default = (
        f"with mpc.horizon not set, the horizon is {DEFAULT_HORIZON_S:g} s, {steps} "
        f"step{'s' if steps > 1 else ''} of dt = {_num(dt)} s"
    )
    if steps < MIN_HORIZON_STEPS:
        return [
            (
                ("simulation", "dt"),
                f"is too coarse for the default controller: {default}, but a torque moves a "
                f"robot's cross-track position only {MIN_HORIZON_STEPS} steps later (turn "
                "rate, heading, then position), so the MPC could not steer any robot onto "
                f"its path or slot; use dt <= {_finest_dt(MIN_HORIZON_STEPS):g} s, or set "
                f"mpc.horizon (steps, at least {MIN_HORIZON_STEPS})",
            )
        ]
    if control_horizon is not None and control_horizon > steps:
        return [
            (
                ("mpc", "control_horizon"),
                f"must be <= the horizon N (found {control_horizon}): {default}; set "
                "mpc.horizon or lower mpc.control_horizon",
            )
        ]
    return []


def run_length_issues(horizon: int | None, simulation: Simulation) -> list[Issue]:
    """A horizon set in the file (``horizon`` steps) that looks further ahead than the whole
    run lasts: such a prediction weighs a future the run never reaches, and long enough it
    makes the QP numerically singular (no solver answers it)."""
    if horizon is None or horizon * simulation.dt <= simulation.duration * (1 + 1e-12):
        return []
    longest = max(1, simulation.steps)
    return [
        (
            ("mpc", "horizon"),
            f"looks {_num(horizon * simulation.dt)} s ahead "
            f"({counted(horizon, 'step', grouped=True)} of dt = {_num(simulation.dt)} s), "
            f"longer than the run (simulation.duration = {_num(simulation.duration)} s); set "
            f"mpc.horizon to at most {counted(longest, 'step', grouped=True)}, or leave it out "
            f"for the default {DEFAULT_HORIZON_S:g} s",
        )
    ]


def horizon_warnings(horizon: int | None, dt: float) -> list[Issue]:
    """Doubtful, not wrong: an unset horizon at a ``dt`` (s) that leaves it fewer steps than
    the default controller's moves (each move one step, no blocking left), beyond what its
    tuning was measured at."""
    steps = default_horizon(dt)
    if horizon is not None or not MIN_HORIZON_STEPS <= steps < DEFAULT_MOVES:
        return []
    return [
        (
            ("simulation", "dt"),
            f"is coarse for the default controller: its {DEFAULT_HORIZON_S:g} s horizon is "
            f"{steps} steps of dt = {_num(dt)} s, fewer than the {DEFAULT_MOVES} moves it was "
            "tuned with (at dt = 0.05 s), so every move is one step and a formation forms "
            f"more slowly; dt <= {_finest_dt(DEFAULT_MOVES):g} s keeps the tuning's move "
            "blocking, or set mpc.horizon and mpc.control_horizon",
        )
    ]


def problem_issues(
    robots: list[Robot], mpc: MPC, dt: float, safety: Safety | None = None, obstacles: int = 0
) -> list[Issue]:
    """QPs too large or too slow for one step, or numerically singular from the start
    (``formcli.scenario.problem_size``), with the safety rows of ``safety`` among
    ``obstacles`` obstacles (none when ``safety`` is None)."""
    from formcli.scenario.problem_size import SafetyRows, conditioning_issues, size_issues

    rows = None if safety is None else SafetyRows.of(safety, len(robots), obstacles, mpc, dt)
    issues = size_issues(mpc, len(robots), rows)
    return issues or conditioning_issues(robots, mpc, dt, rows)


def steps_to_run(steps: int | None, simulation: Simulation, scenario_path: Path) -> int:
    """The control steps a command runs: the scenario's, or ``--steps N`` within them.

    Raises
    ------
    UserError
        ``steps`` is beyond the scenario's duration (the message names the flag, the
        scenario's steps and the fix).
    """
    if steps is None:
        return simulation.steps
    if steps > simulation.steps:
        raise UserError(
            f"--steps {steps}: the scenario has {counted(simulation.steps, 'step')} "
            "(simulation.duration "
            f"{simulation.duration:g} s / dt {simulation.dt:g} s); use at most "
            f"{simulation.steps}, or lengthen simulation.duration in {scenario_path}"
        )
    return steps


# ------------------------------------------------------------ formations that change (issue 21)


def trail_issues(followers: list[Any], convention: str) -> list[Issue]:
    """A ``trail`` slot ahead of its leader: the path ahead is only predicted, so a trail
    follower keeps a slot behind or beside its leader (``formation.followers[i].angle_deg``)."""
    axis = 0.0 if convention == "heading" else math.pi / 2  # (model.formation.offset_angle)
    issues: list[Issue] = []
    for i, f in enumerate(followers):
        along = f.distance * math.cos(math.radians(f.angle_deg) + axis)
        if f.mode == "trail" and along > 1e-9 * f.distance:
            issues.append(
                (
                    ("formation", "followers", i, "angle_deg"),
                    f"follower '{f.name}' is in trail mode but its slot is {along:.3g} m ahead "
                    f"of its leader '{f.leader}' (angle_deg {f.angle_deg:g}, convention "
                    f"{convention}); a trail slot lies on the path behind its leader: choose an "
                    "angle that puts it behind or beside, or mode: rigid",
                )
            )
    return issues


def schedule_issues(
    robot_names: list[str], formation: Any, root_reference: Any, own_reference: list[bool]
) -> list[Issue]:
    """Each ``formation.schedule`` entry a whole formation (``graph_issues`` of its
    followers, trail slots behind their leaders) with the same followers as
    ``formation.followers`` (the root leaders keep their references), and a ``waypoint``
    trigger on a waypoints reference of the root leader that has that point."""
    issues: list[Issue] = []
    before = sorted(f.name for f in formation.followers)
    for e, entry in enumerate(formation.schedule):
        where = ("formation", "schedule", e)
        for loc, message in graph_issues(robot_names, entry.followers, own_reference) + (
            trail_issues(entry.followers, formation.convention)
        ):
            if loc[:2] == ("formation", "followers"):
                loc = (*where, *loc[1:])
            issues.append((loc, message.replace("formation.followers.", f"{_dotted(where)}.")))
        names = sorted(f.name for f in entry.followers)
        if names != before:
            issues.append(
                (
                    (*where, "followers"),
                    f"the formation from this change on lists the followers {_listing(names)}, "
                    f"but formation.followers lists {_listing(before)}; every phase has the same "
                    "followers (and root leaders): list each of them once",
                )
            )
        waypoint = entry.at.waypoint
        if waypoint is not None and root_reference is not None:
            points = getattr(root_reference, "points", None)
            if getattr(root_reference, "type", None) != "waypoints" or points is None:
                issues.append(
                    (
                        (*where, "at", "waypoint"),
                        "a change at a waypoint needs the root leader to track a waypoints "
                        "reference; use at: {time_s: ...} or {distance_m: ...} instead",
                    )
                )
            elif waypoint >= len(points):
                issues.append(
                    (
                        (*where, "at", "waypoint"),
                        f"waypoint {waypoint} is past the reference's last point (it has "
                        f"{len(points)}, numbered from 0)",
                    )
                )
    return issues


def _dotted(loc: tuple) -> str:
    return ".".join(str(part) for part in loc)
