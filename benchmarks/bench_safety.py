"""Safety goals of issue 20: limits, separation and their cost, with the defaults.

    python benchmarks/bench_safety.py             # every part (a few minutes)
    python benchmarks/bench_safety.py --part rows # or: antipodal, cost
    python benchmarks/bench_safety.py --json out.json

Three parts, each printed as a table:

``rows``
    The five runs of issue 20's table (no ``mpc`` or ``safety`` section): the swapping wedge
    (``scenarios/swap-wedge.yaml``), a column of five 1.5 m apart with every follower 1 m
    behind its slot and one with every follower 1 m ahead (the issue does not give the
    spacing: 1 m ahead of a 1 m slot would start on the robot ahead), a chain of five 1.5 m
    apart with every follower 1 m farther and 25 deg off its slot on alternating sides, and a
    chain and a wedge of five on waypoints with 55 deg corners. Per run: the closest pair's
    gap beyond the bodies (m), the peak and lowest speed (m/s), the peak speed over the
    leader's reference speed, the peak |omega| (rad/s), robot-steps whose plan used a limit's
    or a separation's slack, and the formation verdict. Goals: gap > 0, speeds inside
    [-0.2, 2.0] m/s and at most 2x the reference's, |omega| <= 1 rad/s, reached.
``antipodal``
    Eight robots (radius 0.1 m) on a circle of 4 m diameter swap to the opposite points at
    0.5 m/s (8 s in a straight line): formcli's MPC (``scenarios/antipodal8.yaml``, each
    robot its own group with a re-aimed ``goal``) against IR-SIM's ORCA (``ir-sim`` and
    ``pyrvo``, optional: ``pip install -e ".[safety-bench]"``; the part says so when they are
    missing) from the same starts and goals, ORCA with the same radius, 0.05 m of safety
    radius, [-0.2, 0.5] m/s and 1 rad/s. Per method: the closest pair's centres (m; goal >=
    0.25), the time the last robot is within 0.05 m of its goal (goal <= 12 s, 1.5x the
    straight-line time), and compute per robot-step (ms, time.perf_counter around the
    steps).
``cost``
    Compute per robot-step (ms) of ``ClosedLoop.step``: ``scenarios/grid100-curve.yaml``
    with avoidance on and off (the ratio is the goal: <= 2; the limits' rows are in both), and
    grids of 100, 400 and 999 followers (1000 robots, the scenario limit;
    ``examples/make_grid_formation.py --curve``) with avoidance on, each the
    median over its steps after the first (which warms the kernels). Short runs (``STEPS``):
    the ratios, measured in the same run, are the result; the absolute figures follow the
    machine.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))

STEPS = 12  # control steps per cost measurement


# ------------------------------------------------------------------------------- scenarios


def _chain(name: str, offsets, spacing: float = 1.5, reference=None, duration=20.0) -> dict:
    """A leader on ``reference`` and four followers in a chain ``spacing`` m apart (each
    behind the robot ahead), follower k starting at ``offsets[k]`` = (along m, across m) from
    its formed slot."""
    robots = [{"name": "r0", "initial_state": {"x": 0.0, "speed": 1.0}}]
    followers = []
    for k in range(1, 5):
        along, across = offsets[k - 1]
        robots.append(
            {
                "name": f"r{k}",
                "initial_state": {"x": -spacing * k + along, "y": across, "speed": 1.0},
            }
        )
        followers.append(
            {"name": f"r{k}", "leader": f"r{k - 1}", "distance": spacing, "angle_deg": 90.0}
        )
    return {
        "name": name,
        "robots": robots,
        "formation": {"followers": followers},
        "leader_reference": reference or {"type": "line", "speed": 1.0},
        "simulation": {"duration": duration},
    }


def _off_angle(spacing: float, extra: float, degrees: float, side: int) -> tuple[float, float]:
    """Offset (along, across) of a follower ``extra`` m farther from the robot ahead than its
    slot and ``degrees`` off its slot's angle, on ``side`` (+1 left, -1 right); the robot
    ahead taken in its own slot."""
    distance = spacing + extra
    angle = math.radians(degrees) * side
    return spacing - distance * math.cos(angle), distance * math.sin(angle)


_TURN = math.radians(55)
CORNERS = {
    "type": "waypoints",
    "points": [
        [0, 0],
        [12, 0],
        [12 + 12 * math.cos(_TURN), 12 * math.sin(_TURN)],
        [24 + 12 * math.cos(_TURN), 12 * math.sin(_TURN)],
    ],
    "speed": 1.0,
    "turn_radius": 4.0,
}
"""Two 55 deg corners (left, then right), rounded with 4 m arcs."""


def _wedge_corners() -> dict:
    slots = [(1.5, 30.0), (1.5, 150.0), (3.0, 30.0), (3.0, 150.0)]
    robots = [{"name": "r0", "initial_state": {"x": 0.0, "speed": 1.0}}]
    followers = []
    for k, (distance, angle) in enumerate(slots, start=1):
        a = math.radians(angle)
        robots.append(
            {
                "name": f"r{k}",
                "initial_state": {
                    "x": -distance * math.sin(a),
                    "y": distance * math.cos(a),
                    "speed": 1.0,
                },
            }
        )
        followers.append(
            {"name": f"r{k}", "leader": "r0", "distance": distance, "angle_deg": angle}
        )
    return {
        "name": "wedge5-corners",
        "robots": robots,
        "formation": {"followers": followers},
        "leader_reference": CORNERS,
        "simulation": {"duration": 40.0},
    }


def table_rows() -> list[dict]:
    """Issue 20's five table rows (the last one as two runs)."""
    swap = yaml.safe_load((ROOT / "scenarios" / "swap-wedge.yaml").read_text())
    alternating = [_off_angle(1.5, 1.0, 25.0, 1 if k % 2 else -1) for k in range(1, 5)]
    return [
        swap,
        _chain("column5-behind", [(-1.0, 0.0)] * 4),
        _chain("column5-ahead", [(1.0, 0.0)] * 4),
        _chain("chain5-alternating", alternating),
        _chain("chain5-corners", [(0.0, 0.0)] * 4, reference=CORNERS, duration=40.0),
        _wedge_corners(),
    ]


def antipodal() -> tuple[dict, list, list]:
    """``scenarios/antipodal8.yaml`` (each robot its own group with a re-aimed goal), with the
    starts and goals (x, y, heading) for ORCA."""
    scenario = yaml.safe_load((ROOT / "scenarios" / "antipodal8.yaml").read_text())
    starts, goals = [], []
    for robot in scenario["robots"]:
        start = robot["initial_state"]
        heading = math.radians(start["heading_deg"])
        starts.append([start["x"], start["y"], heading])
        goals.append([*robot["reference"]["point"], heading])
    return scenario, starts, goals


# ---------------------------------------------------------------------------------- judging


def _run(data: dict):
    """Run a scenario dict with the closed loop, timing each step: (records, ms per step)."""
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import Scenario

    scenario = Scenario.model_validate(data)
    loop = ClosedLoop(scenario)
    records, times = [], []
    for _ in range(scenario.simulation.steps):
        start = time.perf_counter()
        records.append(loop.step())
        times.append(time.perf_counter() - start)
    return scenario, loop, records, np.array(times)


def _closest(states: np.ndarray, radii: np.ndarray) -> tuple[float, float]:
    """(closest centres m, closest gap beyond the bodies m) over states (k, R, 5)."""
    xy = states[:, :, :2]
    d = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
    idx = np.arange(d.shape[1])
    d[:, idx, idx] = np.inf
    gap = d - (radii[:, None] + radii[None, :])
    return float(d.min()), float(gap.min())


def judge_rows() -> list[dict]:
    from formcli.verdict import VerdictTracker

    out = []
    for data in table_rows():
        scenario, loop, records, _ = _run(data)
        states = np.array([[r.state for r in rec.robots] for rec in records])
        radii = np.array([r.radius for r in scenario.control_order()])
        _, gap = _closest(states, radii)
        tracker = VerdictTracker(
            [f.name for f in scenario.formation.followers],
            scenario.formation.tolerance.to_tolerance(),
        )
        for rec in records:
            tracker.add_step(rec)
        verdict = tracker.verdict(records[-1].time)
        from formcli.scenario.trajectory import peak_speed

        reference = peak_speed(
            scenario.reference_of(scenario.root),
            scenario.simulation.duration,
            scenario.simulation.dt,
        )[0]
        slack = loop.summary()["safety_slack"]
        out.append(
            {
                "scenario": scenario.name,
                "closest_gap_m": gap,
                "peak_speed_mps": float(states[:, :, 3].max()),
                "lowest_speed_mps": float(states[:, :, 3].min()),
                "peak_over_reference": float(states[:, :, 3].max()) / reference,
                "peak_omega_radps": float(np.abs(states[:, :, 4]).max()),
                "slack_robot_steps": {k: v["robot_steps"] for k, v in slack.items()},
                "reached": bool(verdict.reached),
            }
        )
    return out


def judge_antipodal() -> list[dict]:
    data, starts, goals = antipodal()
    # a QP the SDN does not solve is counted and daqp's answer applied, so the run goes on
    data["solver"] = {"name": "sdn", "on_failure": {"fallback": "daqp"}}
    scenario, loop, records, times = _run(data)
    states = np.array([[r.state for r in rec.robots] for rec in records])
    centres, _ = _closest(states, np.full(len(starts), 0.1))
    fallbacks = loop.summary()["policy_uses"].get("fallback:daqp", 0)
    slack = loop.summary()["safety_slack"]
    mpc = {
        "method": "formcli MPC (sdn)",
        "closest_centres_m": centres,
        **_arrival(states[:, :, :2], goals, scenario.simulation.dt),
        "ms_per_robot_step": 1e3 * float(np.median(times[1:])) / len(starts),
        "sdn_fallbacks": fallbacks,
        "slack_robot_steps": {k: v["robot_steps"] for k, v in slack.items()},
    }
    rows = [mpc]
    rows.append(_orca(starts, goals, scenario.simulation.dt, scenario.simulation.steps))
    return rows


def _arrival(xy: np.ndarray, goals: list, dt: float) -> dict:
    """The time (s) from which every robot stays within 0.05 m of its goal (None: never)."""
    error = np.linalg.norm(xy - np.array(goals)[None, :, :2], axis=-1)
    within = np.all(error <= 0.05, axis=1)
    if not within[-1]:
        return {"arrival_s": None, "final_max_error_m": float(error[-1].max())}
    first = len(within) - int(np.argmin(within[::-1])) if not within.all() else 0
    return {"arrival_s": first * dt, "final_max_error_m": float(error[-1].max())}


def _orca(starts: list, goals: list, dt: float, steps: int) -> dict:
    try:
        import irsim  # noqa: F401
        import pyrvo  # noqa: F401
    except ImportError as exc:
        return {
            "method": "IR-SIM ORCA",
            "skipped": f'not installed ({exc}); pip install -e ".[safety-bench]"',
        }
    import tempfile

    import irsim

    world = {
        "world": {
            "height": 6,
            "width": 6,
            "step_time": dt,
            "offset": [-3, -3],
            "collision_mode": "unobstructed",
        },
        "robot": [
            {
                "number": len(starts),
                "kinematics": {"name": "diff"},
                "distribution": {"name": "manual"},
                "shape": {"name": "circle", "radius": 0.1},
                "state": starts,
                "goal": goals,
                "vel_min": [-0.2, -1.0],
                "vel_max": [0.5, 1.0],
                "acce": [10.0, 10.0],
                "goal_threshold": 0.05,
                "group_behavior": {
                    "name": "orca",
                    "neighborDist": 3.0,
                    "maxNeighbors": 8,
                    "timeHorizon": 2.0,
                    "timeHorizonObst": 2.0,
                    "safe_radius": 0.05,
                },
            }
        ],
    }  # fmt: skip
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "antipodal.yaml"
        path.write_text(yaml.safe_dump(world))
        env = irsim.make(str(path), display=False, log_level="ERROR")
        xy, times = [], []
        for _ in range(steps):
            start = time.perf_counter()
            env.step()
            times.append(time.perf_counter() - start)
            xy.append([np.asarray(r.state).ravel()[:2] for r in env.robot_list])
    xy = np.array(xy)
    states = np.concatenate([xy, np.zeros((*xy.shape[:2], 3))], axis=2)
    centres, _ = _closest(states, np.full(len(starts), 0.1))
    return {
        "method": "IR-SIM ORCA",
        "closest_centres_m": centres,
        **_arrival(xy, goals, dt),
        "ms_per_robot_step": 1e3 * float(np.median(times[1:])) / len(starts),
    }


def _cost(data: dict) -> float:
    """Median ms per robot-step of ``ClosedLoop.step`` over ``STEPS`` steps after the first."""
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import Scenario

    scenario = Scenario.model_validate(data)
    loop = ClosedLoop(scenario)
    loop.step()
    times = []
    for _ in range(STEPS):
        start = time.perf_counter()
        loop.step()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times)) / len(scenario.robots)


def judge_cost() -> dict:
    from make_grid_formation import grid_formation

    grid = yaml.safe_load((ROOT / "scenarios" / "grid100-curve.yaml").read_text())
    off = copy.deepcopy(grid)
    off["safety"] = {"avoid_robots": False}
    on_ms, off_ms = _cost(grid), _cost(off)
    sizes = {}
    for rows, columns in ((10, 10), (20, 20), (27, 37)):  # 1000 robots: the scenario limit
        sizes[rows * columns] = _cost(grid_formation(rows, columns, curve=True))
    return {
        "grid100_on_ms": on_ms,
        "grid100_off_ms": off_ms,
        "ratio": on_ms / off_ms,
        "sizes_ms": sizes,
    }


# ---------------------------------------------------------------------------------- output


def _print_rows(rows: list[dict]) -> None:
    print("issue 20's table, defaults (gap: closest pair beyond the bodies)")
    print(
        f"{'scenario':22} {'gap m':>7} {'peak u':>7} {'low u':>7} {'u/ref':>6} "
        f"{'|w| max':>8} {'reached':>8}  slack robot-steps"
    )
    for r in rows:
        print(
            f"{r['scenario']:22} {r['closest_gap_m']:7.3f} {r['peak_speed_mps']:7.3f} "
            f"{r['lowest_speed_mps']:7.3f} {r['peak_over_reference']:6.2f} "
            f"{r['peak_omega_radps']:8.3f} "
            f"{'yes' if r['reached'] else 'NO':>8}  {r['slack_robot_steps']}"
        )


def _print_antipodal(rows: list[dict]) -> None:
    print(
        "antipodal swap, 8 robots of radius 0.1 m, 4 m circle, 0.5 m/s (goals: >= 0.25 m, <= 12 s)"
    )
    for r in rows:
        if "skipped" in r:
            print(f"  {r['method']}: skipped, {r['skipped']}")
            continue
        arrival = "never" if r["arrival_s"] is None else f"{r['arrival_s']:.2f} s"
        print(
            f"  {r['method']:20} closest centres {r['closest_centres_m']:.3f} m, all within 0.05 m "
            f"from {arrival} (largest final error {r['final_max_error_m']:.3f} m), "
            f"{r['ms_per_robot_step']:.3f} ms per robot-step"
        )
        if "sdn_fallbacks" in r:
            print(
                f"    QPs the SDN did not solve (daqp's answer applied): {r['sdn_fallbacks']}; "
                f"slack robot-steps {r['slack_robot_steps']}"
            )


def _print_cost(cost: dict) -> None:
    print("compute per robot-step of ClosedLoop.step (median, ms)")
    print(
        f"  grid100-curve: avoidance on {cost['grid100_on_ms']:.3f}, "
        f"off {cost['grid100_off_ms']:.3f}, "
        f"ratio {cost['ratio']:.2f} (goal <= 2)"
    )
    first = cost["sizes_ms"][min(cost["sizes_ms"])]
    for size, ms in cost["sizes_ms"].items():
        print(
            f"  grid of {size:4d} followers, avoidance on: {ms:.3f} ms "
            f"({ms / first:.2f}x the 100's)"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("rows", "antipodal", "cost", "all"), default="all")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    results: dict = {}
    if args.part in ("rows", "all"):
        results["rows"] = judge_rows()
        _print_rows(results["rows"])
    if args.part in ("antipodal", "all"):
        results["antipodal"] = judge_antipodal()
        _print_antipodal(results["antipodal"])
    if args.part in ("cost", "all"):
        results["cost"] = judge_cost()
        _print_cost(results["cost"])
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
