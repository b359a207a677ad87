"""Formations that change shape (issue 21): the goals' table, measured from the run logs.

Runs the gallery's formation-change scenarios (``scenarios/line-to-wedge.yaml``,
``scenarios/trail-column8.yaml``, ``scenarios/doorway.yaml`` when present) and a column of
four on 90 deg corners in ``rigid`` and in ``trail`` mode, each through ``formcli.api.run``
(so every figure is read back from the MCAP log), and prints per scenario: each phase's
settle time after its change, the largest slot error 10 s after each change, the closest
pair against the sum of the bodies' radii, the largest distance of a follower from its
leader's travelled path, the slowest forward speed and the largest |omega|, and for an
``assign: optimal`` change the total distance from robots to slots against the best
assignment's (every permutation tried).

    python benchmarks/bench_formations.py            # every case
    python benchmarks/bench_formations.py column4    # the cases named

The gallery's tests (``tests/test_gallery_formations.py``) import the measurements below.
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

if TYPE_CHECKING:
    from formcli.api import Run

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

#: The corners of the column tests: a left and a right turn of 90 deg (m).
CORNERS = [[0.0, 0.0], [12.0, 0.0], [12.0, 12.0], [24.0, 12.0]]


def column(mode: str, count: int = 4, gap: float = 1.5, duration: float = 40.0) -> dict:
    """A column of ``count`` robots ``gap`` m apart, each following the one ahead in
    ``mode``, on the 90 deg corners of :data:`CORNERS` with ``turn_radius: 0``."""
    robots = [{"name": "r0", "initial_state": {"x": 0.0, "speed": 1.0}}]
    followers = []
    for i in range(1, count):
        robots.append({"name": f"r{i}", "initial_state": {"x": -gap * i, "speed": 1.0}})
        followers.append(
            {"name": f"r{i}", "leader": f"r{i - 1}", "distance": gap, "angle_deg": 90.0}
        )
        followers[-1]["mode"] = mode
    return {
        "name": f"column{count}-{mode}",
        "robots": robots,
        "formation": {"followers": followers},
        "leader_reference": {"type": "waypoints", "points": CORNERS, "turn_radius": 0.0},
        "simulation": {"dt": 0.05, "duration": duration},
    }


def gallery(stem: str, **changes: object) -> dict:
    """The gallery scenario ``scenarios/STEM.yaml`` as data, top-level keys replaced."""
    data = yaml.safe_load((SCENARIOS / f"{stem}.yaml").read_text(encoding="utf-8"))
    data.update(changes)
    return data


# ---------------------------------------------------------------- measurements from a Run


def positions(run) -> np.ndarray:
    """Every robot's positions, (k, R, 2) m, in the log's robot order."""
    return np.stack([r.state[:, :2] for r in run.robots.values()], axis=1)


def path_deviation(run, after_s: float) -> dict[str, float]:
    """Per follower, the largest distance (m) from its leader's travelled path (the
    leader's logged positions up to the same step) from ``after_s`` on."""
    names = list(run.robots)
    out = {}
    for name, robot in run.robots.items():
        if robot.leader is None:
            continue
        lead = run.robots[robot.leader].state[:, :2]
        own = robot.state[:, :2]
        worst = 0.0
        for k in np.flatnonzero(robot.time >= after_s - 1e-9):
            worst = max(worst, _to_polyline(own[k], lead[: k + 1]))
        out[name] = worst
    assert set(out) <= set(names)
    return out


def _to_polyline(point: np.ndarray, path: np.ndarray) -> float:
    a, b = path[:-1], path[1:]
    ab = b - a
    length = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
    t = np.clip(np.sum((point - a) * ab, axis=1) / length, 0.0, 1.0)
    nearest = a + t[:, None] * ab
    return float(np.min(np.hypot(*(point - nearest).T)))


def closest_pair(run, radii: dict[str, float]) -> tuple[float, float, str]:
    """The smallest body gap over the run: (centre distance m, minus the sum of the two
    radii m, "a-b")."""
    names = list(run.robots)
    xy = positions(run)
    best = (np.inf, np.inf, "")
    for i, j in itertools.combinations(range(len(names)), 2):
        d = np.hypot(*(xy[:, i] - xy[:, j]).T)
        k = int(np.argmin(d))
        gap = float(d[k]) - radii[names[i]] - radii[names[j]]
        if gap < best[1]:
            best = (float(d[k]), gap, f"{names[i]}-{names[j]}")
    return best


def slot_error(run, start_s: float, end_s: float) -> float:
    """The largest distance (m) of any follower from its slot (the reference its record
    holds) over the steps of ``[start_s, end_s)``."""
    worst = 0.0
    for robot in run.robots.values():
        if robot.leader is None:
            continue
        window = (robot.time >= start_s - 1e-9) & (robot.time < end_s - 1e-9)
        error = np.hypot(*(robot.state[window, :2] - robot.reference[window, :2]).T)
        worst = max(worst, float(np.max(error, initial=0.0)))
    return worst


def assignment_costs(run, data: dict, change: dict) -> tuple[float, float]:
    """At a formation change: the total distance (m) from the robots to the slots they took
    and the least total distance of any assignment (every permutation). The slots are where
    the loop places them for the assignment (``formcli.loop.schedule.slot_positions``, the
    phase's ideal poses about the root leaders' logged poses at the change's step)."""
    from formcli.loop.schedule import slot_positions
    from formcli.scenario import Scenario

    shape = Scenario.model_validate(data).formation
    followers = ([shape.followers] + [e.followers for e in shape.schedule])[change["phase"]]
    k = int(change["step"])
    states = {name: r.state[k] for name, r in run.robots.items()}
    place = slot_positions(followers, states, shape.convention)
    assignment = change["assignment"]  # slot -> robot
    robots = list(assignment.values())

    def total(pairs) -> float:
        return sum(float(np.hypot(*(states[r][:2] - place[s][:2]))) for s, r in pairs)

    slots = list(assignment)
    best = min(total(zip(slots, perm, strict=True)) for perm in itertools.permutations(robots))
    return total(assignment.items()), best


def wall_clearance(run, data: dict) -> float:
    """The smallest gap (m) between a body and an obstacle over the run (each obstacle's
    ``distance_and_normal`` from the scenario, minus the robot's radius)."""
    from formcli.scenario import Scenario

    scenario = Scenario.model_validate(data)
    radii = radii_of(data)
    worst = np.inf
    for name, robot in run.robots.items():
        for obstacle in scenario.obstacles:
            distance, _ = obstacle.distance_and_normal(robot.state[:, :2], robot.time)
            worst = min(worst, float(np.min(distance)) - radii[name])
    return worst


def last_past(run, data: dict) -> float:
    """The first time (s) every robot is past the scenario's walls (their largest x, plus
    half their thickness and the robot's radius)."""
    walls = [o for o in data.get("obstacles", []) if o["type"] == "wall"]
    beyond = max(max(p[0] for p in w["points"]) + w.get("thickness", 0.1) / 2 for w in walls)
    radii = radii_of(data)
    past = np.all([r.state[:, 0] > beyond + radii[name] for name, r in run.robots.items()], axis=0)
    return float(run.time[int(np.argmax(past))])


def radii_of(data: dict) -> dict[str, float]:
    from formcli.scenario import Scenario

    scenario = Scenario.model_validate(data)
    return {r.name: r.radius for r in scenario.robots}


def measure(data: dict, settle_s: float = 10.0, run: Run | None = None) -> dict:
    """Run ``data`` (a scenario mapping) and measure the goals from its log; ``run``: its
    run, already made (``seconds`` is then None)."""
    from formcli import api

    seconds = None
    if run is None:
        started = time.perf_counter()
        run = api.run(data)
        seconds = time.perf_counter() - started
    formation = run.summary["formation"]
    phases = formation.get("phases", [])
    changes = run.log.result.extra.get("formation_changes", []) if run.log.result else []
    states = np.concatenate([r.state for r in run.robots.values()])
    distance, gap, pair = closest_pair(run, radii_of(data))
    out = {
        "name": data.get("name", "?"),
        "seconds": seconds,
        "reached": run.verdict.reached,
        "phases": phases,
        "slot_error_after_10s": [
            slot_error(run, p["start_s"] + 10.0, p["end_s"] + 1e-6) for p in phases[1:]
        ],
        "closest": (distance, gap, pair),
        "min_speed": float(np.min(states[:, 3])),
        "max_omega": float(np.max(np.abs(states[:, 4]))),
        "deviation": path_deviation(run, settle_s),
        "assignments": [assignment_costs(run, data, c) for c in changes if c["phase"] > 0],
        "run": run,
    }
    if data.get("obstacles"):
        out["clearance"] = wall_clearance(run, data)
        out["passed_s"] = last_past(run, data)
    return out


CASES = {
    "column4-rigid": lambda: column("rigid"),
    "column4-trail": lambda: column("trail"),
    "line-to-wedge": lambda: gallery("line-to-wedge"),
    "line-to-wedge-fixed": lambda: (
        gallery("line-to-wedge", name="line-to-wedge-fixed")
        | {"formation": gallery("line-to-wedge")["formation"] | {"assign": "fixed"}}
    ),
    "trail-column8": lambda: gallery("trail-column8"),
    "doorway": lambda: gallery("doorway"),
}


def _row(m: dict) -> str:
    settle = ", ".join(
        "-" if p["settle_time_s"] is None else f"{p['settle_time_s']:.2f}" for p in m["phases"]
    )
    distance, gap, pair = m["closest"]
    deviation = max(m["deviation"].values(), default=float("nan"))
    cost = "; ".join(f"{a:.3f} vs {b:.3f} m" for a, b in m["assignments"]) or "-"
    slot = ", ".join(f"{e:.3f}" for e in m["slot_error_after_10s"]) or "-"
    return (
        f"| {m['name']} | {'yes' if m['reached'] else 'no'} | {settle or '-'} | {slot} | "
        f"{pair} {distance:.3f} m ({gap:+.3f}) | {deviation:.3f} | {m['min_speed']:.3f} | "
        f"{m['max_omega']:.3f} | {cost} | {m['seconds']:.1f} |"
    )


def main(names: list[str]) -> None:
    chosen = names or [n for n in CASES if n != "doorway" or (SCENARIOS / "doorway.yaml").exists()]
    print(
        "| case | reached | settle time per phase (s after its change) | slot error 10 s after "
        "each change (m) | closest pair (gap to radii) | max distance from leader's path "
        "after 10 s (m) | min speed (m/s) | max abs omega (rad/s) | distance to slots taken "
        "vs best | run (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    walls = []
    for name in chosen:
        m = measure(CASES[name]())
        print(_row(m), flush=True)
        if "clearance" in m:
            walls.append(m)
    for m in walls:
        last = m["phases"][-1]
        reformed = max((r["settled_at_s"] or np.nan) for r in last["robots"].values())
        print(
            f"\n{m['name']}: closest body to an obstacle {m['clearance']:.3f} m; every robot "
            f"past the wall at t = {m['passed_s']:.2f} s; the last formation re-formed at "
            f"t = {reformed:.2f} s, {reformed - m['passed_s']:.2f} s later"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
