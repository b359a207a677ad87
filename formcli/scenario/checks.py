"""Rules across the sections of a scenario, and the helpers every rule uses.

Each rule takes plain inputs (robot names, follower entries, limits, the reference...) and
returns ``(location, message)`` issues, so that it runs both on a validated scenario
(``models.Scenario``) and, when the file as a whole is not valid, on whatever parts of the raw
data are valid on their own (``load``): one problem never hides another.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

from ..errors import RULE_ERROR, did_you_mean

if TYPE_CHECKING:
    from .models import MPC, Follower, Limits, Robot, Simulation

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


def graph_issues(robot_names: list[str], formation: list[Follower]) -> list[Issue]:
    """Unique names, followers that are robots with a leader that is one, no cycles, one root."""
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
                "exactly one robot must be the root leader (not listed as a follower); found 0",
            )
        )
    for i in roots[1:]:
        issues.append(
            (
                ("robots", i, "name"),
                f"exactly one robot must be the root leader (not listed as a follower); found "
                f"{len(roots)}: {', '.join(robot_names[k] for k in roots)}. Add "
                f"'{robot_names[i]}' to formation.followers with its leader, distance and "
                "angle_deg",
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


def problem_issues(robots: list[Robot], mpc: MPC, dt: float) -> list[Issue]:
    """QPs too large or too slow for one step, or numerically singular from the start
    (``formcli.problem_size``)."""
    from ..problem_size import conditioning_issues, size_issues

    issues = size_issues(mpc, len(robots))
    return issues or conditioning_issues(robots, mpc, dt)
