"""The safety gallery of scenarios/, run with the defaults: its table and its picture.

    python benchmarks/safety_gallery.py                                  # the table
    python benchmarks/safety_gallery.py --figure docs/figures/safety_gallery.png

Each scenario is run through ``formcli.run`` (a log in a temporary folder) and judged from
that log, as ``formcli inspect`` judges it. Per scenario, as the Markdown table of README.md:
the closest pair of robots (centre distance, m, and when), the smallest clearance of a body
to an obstacle (m beyond its radius), the settle time (the latest follower's
``settled_at_s``; for robots that are each their own group with a goal, the time from which
every one stays within ``ARRIVED_M`` of its goal), the peak forward speed (m/s), the peak
|omega| (rad/s), and both verdicts. ``--figure`` draws each run: the paths, the bodies at
their radius every ``SNAPSHOT_S`` seconds (faint) and at the closest pair's moment (solid),
the obstacles (a moving one where it is at those moments).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

import formcli
from formcli.scenario import load_scenario
from formcli.scenario.trajectory import Goal

ROOT = Path(__file__).resolve().parents[1]
GALLERY = (
    "swap-wedge",
    "crossing-wedges",
    "column-obstacles",
    "wedge-moving-obstacle",
    "antipodal8",
)
VIEW = {
    "swap-wedge": (-1.5, 8.5, -2.0, 2.0),
    "crossing-wedges": (-5.0, 5.0, -4.0, 4.0),
    "column-obstacles": (2.0, 22.0, -2.5, 2.5),
    "wedge-moving-obstacle": (1.0, 13.0, -3.0, 3.0),
}
"""The window (x0, x1, y0, y1, m) each panel shows: where the robots meet (else all)."""
ARRIVED_M = 0.05  # m from a goal (issue 20's goal for the antipodal swap)
SNAPSHOT_S = 2.0  # s between the faint bodies of the picture


def judge(name: str, folder: Path) -> dict:
    """Run gallery scenario ``name`` to its end, with its log in ``folder``: the row."""
    path = ROOT / "scenarios" / f"{name}.yaml"
    scenario, _ = load_scenario(path)
    run = formcli.run(path, log=folder / f"{name}.mcap")
    states = np.stack([run.robots[r.name].state for r in scenario.robots], axis=1)  # (k, R, 5)
    settled = [v.settled_at_s for v in run.verdict.robots.values()]
    goals = [r for r in scenario.robots if isinstance(r.reference, Goal)]
    if settled:
        settle = None if None in settled else max(settled)
    else:
        settle = _arrival(run, goals)
    safety = run.safety
    return {
        "name": name,
        "run": run,
        "scenario": scenario,
        "states": states,
        "pair": safety.min_pair,
        "pair_m": safety.min_pair_distance_m,
        "clearance_m": safety.min_obstacle_clearance_m,
        "settle_s": settle,
        "arrival": not settled,
        "peak_speed": float(states[:, :, 3].max()),
        "peak_omega": float(np.abs(states[:, :, 4]).max()),
        "safe": safety.safe,
        "reached": run.verdict.reached,
        "not_converged": run.solver_stats.not_converged,
    }


def _arrival(run: formcli.Run, goals: list) -> float | None:
    """The time (s) from which every robot of ``goals`` stays within ``ARRIVED_M`` of its
    goal point; None when one is not there at the end."""
    within = None
    for robot in goals:
        log = run.robots[robot.name]
        near = np.hypot(*(log.state[:, :2] - np.asarray(robot.reference.point)).T) <= ARRIVED_M
        within = near if within is None else within & near
    if within is None or not within[-1]:
        return None
    outside = np.flatnonzero(~within)
    time = run.robots[goals[0].name].time
    return float(time[outside[-1] + 1]) if outside.size else float(time[0])


def table(rows: list[dict]) -> str:
    lines = [
        "| scenario | closest pair (m) | smallest clearance (m) | settled at (s) | "
        "peak speed (m/s) | peak \\|omega\\| (rad/s) | verdicts |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        pair = r["pair"]
        closest = (
            "-"
            if pair is None
            else f"{r['pair_m']:.3f} ({' and '.join(pair['robots'])}, t = {pair['time_s']:.2f} s)"
        )
        clearance = "-" if r["clearance_m"] is None else f"{r['clearance_m']:.3f}"
        if r["settle_s"] is None:
            settle = "never"
        else:
            settle = f"{r['settle_s']:.2f}" + (" (at the goals)" if r["arrival"] else "")
        verdicts = ("safe" if r["safe"] else "NOT safe") + (
            "" if r["arrival"] else (", reached" if r["reached"] else ", NOT reached")
        )
        if r["not_converged"]:
            verdicts += f", {r['not_converged']} QPs not converged"
        lines.append(
            f"| `{r['name']}` | {closest} | {clearance} | {settle} | {r['peak_speed']:.3f} | "
            f"{r['peak_omega']:.3f} | {verdicts} |"
        )
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure  # no pyplot: no backend, no global figures

    columns = 3
    fig = Figure(figsize=(15, 7.5))
    axes = fig.subplots(math.ceil(len(rows) / columns), columns, squeeze=False)
    for ax, r in zip(axes.flat, rows, strict=False):
        _panel(ax, r)
    for ax in list(axes.flat)[len(rows) :]:
        ax.set_visible(False)
    fig.suptitle("Safety gallery, defaults: paths, bodies every 2 s, closest pair (solid)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _panel(ax, r: dict) -> None:
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as PolygonPatch

    run, scenario, states = r["run"], r["scenario"], r["states"]
    times = run.robots[scenario.robots[0].name].time
    every = max(1, int(round(SNAPSHOT_S / run.dt)))
    snapshots = list(range(0, len(times), every))
    closest = None
    if r["pair"] is not None:
        closest = int(np.argmin(np.abs(times - r["pair"]["time_s"])))
    colors = plt_colors(len(scenario.robots))
    for i, robot in enumerate(scenario.robots):
        xy = states[:, i, :2]
        ax.plot(xy[:, 0], xy[:, 1], lw=1.0, color=colors[i])
        for k in snapshots:
            ax.add_patch(Circle(xy[k], robot.radius, color=colors[i], alpha=0.18, lw=0))
        if closest is not None and robot.name in r["pair"]["robots"]:
            ax.add_patch(Circle(xy[closest], robot.radius, color=colors[i], alpha=0.9, lw=0))
    for obstacle in scenario.obstacles:
        moments = snapshots if obstacle.moves() else [0]
        for k in moments:
            alpha = 0.25 if obstacle.moves() else 0.6
            at = np.array([times[k]])
            if obstacle.type in ("circle", "moving_circle"):
                centre = obstacle.centers(at)[0] if obstacle.moves() else obstacle.center
                ax.add_patch(Circle(centre, obstacle.radius, color="firebrick", alpha=alpha))
            elif obstacle.type == "polygon":
                ax.add_patch(PolygonPatch(obstacle.points, color="firebrick", alpha=alpha))
            else:  # a wall: its centre line, as thick as it is (a band of points)
                (x0, y0), (x1, y1) = obstacle.points
                ax.plot([x0, x1], [y0, y1], color="firebrick", alpha=alpha, lw=3)
    clearance = "" if r["clearance_m"] is None else f", clearance {r['clearance_m']:.2f} m"
    closest_text = "" if r["pair_m"] is None else f"closest pair {r['pair_m']:.2f} m"
    ax.set_title(f"{r['name']}: {closest_text}{clearance}", fontsize="medium")
    if r["name"] in VIEW:
        x0, x1, y0, y1 = VIEW[r["name"]]
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plt_colors(count: int) -> list:
    """``count`` distinct colours (matplotlib's tab10, then tab20)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if count <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(count)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, help="also draw the runs into this PNG")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="formcli-safety-gallery-") as folder:
        rows = [judge(name, Path(folder)) for name in GALLERY]
        print(table(rows))
        if args.figure:
            figure(rows, args.figure)
            print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
