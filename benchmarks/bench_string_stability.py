"""String stability: does a column of followers amplify its leader's transients?

    python benchmarks/bench_string_stability.py          # depths 1, 2, 5, 10, both modes
    python benchmarks/bench_string_stability.py --json out.json
    python benchmarks/bench_string_stability.py --path circle   # or waypoints

A column of ``depth`` followers, each 1 m behind the robot ahead (``angle_deg: 90`` in the
lateral convention), follows a leader that starts at 0.6 m/s and accelerates to its
reference's 1 m/s while the reference turns onto the parabola ``y = 0.02 (x - 3)^2`` (turn
rate up to 0.04 rad/s, growing speed along the path). Every robot starts in its slot at
0.6 m/s. The scenario has no ``mpc`` section (the default controller); only
``formation.information`` changes between the two runs of each depth. ``--path circle``
(a 10 m circle entered from the start, a step in curvature) and ``--path waypoints`` (an S
of lines and 6 m arcs) run the same columns on harder paths; the goal is the parabola's.

- ``positions``: each follower extrapolates its leader from its two last measured poses
  (the paper);
- ``plan``: each leader passes the poses its MPC of the same step predicts to its followers.

Printed per depth and mode, for the last robot of the column after the first 2 s (the start
transient of the leader's own acceleration): the peak deviation of its speed from the speed
of the robot ahead (m/s), the peak |distance error| to the robot ahead (m), and, for
reference, the peak deviation of its speed from the leader's (m/s) with that deviation at
the end of the run. String-stable: the first two, each link's own errors, do not grow with
the depth; the goal is depth 10's no larger than depth 1's with ``plan``.

Why the robot ahead and not the leader: on a curve, a column of slots each 1 m behind its
own leader is not a line of robots on one path. Every slot behind a turning robot swings
out by the turn (its speed is ``sqrt(v^2 + (omega d)^2)``), so in the formed column each
robot moves a little faster than the one ahead and the tenth about ``10 (omega d)^2 / 2v``
(~5 mm/s here) faster than the leader, however well it holds its slot: the last column
(``final speed gap to the leader``) shows it, with every distance error of the column
below 0.1 mm by then.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from formcli.loop.closed_loop import ClosedLoop
from formcli.scenario import Scenario

DEPTHS = (1, 2, 5, 10)
MODES = ("positions", "plan")
SETTLE_S = 2.0
START_SPEED = 0.6  # m/s
CURVATURE = 0.02  # 1/m

#: The leader's reference and the run's duration (s) of each ``--path``; every path starts
#: at the origin heading along +x. ``parabola`` is the goal's.
PATHS = {
    "parabola": (
        {
            "type": "straight_quadratic",
            "speed_x": 1.0,
            "curve_start_x": 3.0,
            "curvature": CURVATURE,
        },
        15.0,
    ),
    # a 10 m circle entered from the start: a step of 0.1 1/m in curvature
    "circle": (
        {
            "type": "circle",
            "center": [0.0, 10.0],
            "radius": 10.0,
            "speed": 1.0,
            "start_angle_deg": -90.0,
        },
        20.0,
    ),
    # an S of straight lines and 6 m arcs
    "waypoints": (
        {
            "type": "waypoints",
            "speed": 1.0,
            "turn_radius": 6.0,
            "points": [[0, 0], [10, 0], [20, 8], [30, 8], [40, 0], [60, 0]],
        },
        40.0,
    ),
}


def column(depth: int, information: str, path: str = "parabola") -> Scenario:
    """The column scenario of ``depth`` followers behind a leader on ``path``."""
    reference, duration = PATHS[path]
    robots = [{"name": "leader", "initial_state": {"x": 0.0, "speed": START_SPEED}}]
    followers = []
    for i in range(1, depth + 1):
        robots.append({"name": f"c{i}", "initial_state": {"x": -float(i), "speed": START_SPEED}})
        ahead = "leader" if i == 1 else f"c{i - 1}"
        followers.append({"name": f"c{i}", "leader": ahead, "distance": 1.0, "angle_deg": 90.0})
    return Scenario.model_validate(
        {
            "name": f"column{depth}-{information}-{path}",
            "robots": robots,
            "formation": {"followers": followers, "information": information},
            "leader_reference": reference,
            "simulation": {"dt": 0.05, "duration": duration},
        }
    )


def peaks(depth: int, information: str, path: str = "parabola") -> dict:
    """Peak speed deviations (m/s) and peak |distance error| (m) of the column's last robot
    after the first ``SETTLE_S`` seconds, with the run's wall time (s)."""
    loop = ClosedLoop(column(depth, information, path))
    last, ahead = f"c{depth}", "leader" if depth == 1 else f"c{depth - 1}"
    gap_ahead, gap_root, distance_error, omega = [], [], [], []
    start = time.perf_counter()
    for record in loop.run():
        by_name = {r.name: r for r in record.robots}
        omega.append(max(abs(r.state[4]) for r in record.robots))
        if record.time < SETTLE_S - 1e-9:
            continue
        speed = by_name[last].state[3]
        gap_ahead.append(abs(speed - by_name[ahead].state[3]))
        gap_root.append(speed - by_name["leader"].state[3])
        distance_error.append(abs(by_name[last].distance - by_name[last].desired_distance))
    return {
        "peak_speed_deviation_ahead": float(np.max(gap_ahead)),
        "peak_distance_error": float(np.max(distance_error)),
        "peak_speed_deviation": float(np.max(np.abs(gap_root))),
        "final_speed_gap_root": float(gap_root[-1]),
        "peak_abs_omega": float(np.max(omega)),
        "wall_s": time.perf_counter() - start,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="also write the figures to this JSON file")
    parser.add_argument("--depths", default=",".join(map(str, DEPTHS)))
    parser.add_argument(
        "--path", choices=sorted(PATHS), default="parabola", help="the leader's path"
    )
    args = parser.parse_args(argv)
    depths = [int(d) for d in args.depths.split(",")]
    table: dict = {mode: {} for mode in MODES}
    print(
        "| information | depth | peak speed deviation from the robot ahead (m/s) | "
        "peak distance error (m) | peak speed deviation from the leader (m/s) | "
        "final speed gap to the leader (m/s) | peak abs(omega) (rad/s) |"
    )
    print("|---|---|---|---|---|---|---|")
    for mode in MODES:
        for depth in depths:
            row = peaks(depth, mode, args.path)
            table[mode][depth] = row
            print(
                f"| {mode} | {depth} | {row['peak_speed_deviation_ahead']:.4f} | "
                f"{row['peak_distance_error']:.4f} | {row['peak_speed_deviation']:.4f} | "
                f"{row['final_speed_gap_root']:+.4f} | {row['peak_abs_omega']:.3f} |",
                flush=True,
            )
    plan = table["plan"]
    if 1 in plan and 10 in plan:
        stable = all(
            plan[10][key] <= plan[1][key]
            for key in ("peak_speed_deviation_ahead", "peak_distance_error")
        )
        print(f"plan, depth 10 against depth 1: {'not larger' if stable else 'LARGER'}")
    if args.json:
        with open(args.json, "w") as out:
            json.dump(table, out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
