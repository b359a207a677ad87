"""Run the gallery of scenarios/ with the default controller: the table and the picture.

    python examples/gallery.py                           # table only
    python examples/gallery.py --figure docs/figures/gallery.png
    python examples/gallery.py --variants                # one option changed at a time

Prints, per scenario, the verdict's settle time (the latest follower's ``settled_at_s``), the
peak wheel torque, the peak |omega|, the lowest speed and the wall time of the run, as the
Markdown table of docs/FORMATIONS.md; ``--figure`` draws every robot's trajectory (circles:
the start, crosses: the end). ``--variants`` runs the first four scenarios again with one
option of the defaults changed at a time (the table of docs/FORMATIONS.md that chose them):
settle time, peak |omega| (rad/s) and lowest speed (m/s) per cell.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from formcli.closed_loop import ClosedLoop
from formcli.scenario import Scenario, load_scenario
from formcli.verdict import VerdictTracker

ROOT = Path(__file__).resolve().parents[1]
GALLERY = ("offslot", "column6", "diamond-circle", "v7-waypoints", "grid100-curve")


#: One option changed from the defaults at a time: the sections' fields to override.
PAPER_CONTROLLER = {
    "mpc": {
        "horizon": 20,
        "control_horizon": 3,
        "move_blocking": "none",
        "error_frame": "world",
        "Q": [100, 500, 0.1],
        "speed_weights": [0, 0],
    },
    "formation": {"information": "positions", "approach": None, "slot_heading": "leader"},
}
VARIANTS = {
    "defaults": {},
    "the paper's controller": PAPER_CONTROLLER,
    "N = 20, Nu = 3, no blocking": {
        "mpc": {"horizon": 20, "control_horizon": 3, "move_blocking": "none"}
    },
    "N = 60, Nu = 6, no blocking": {"mpc": {"move_blocking": "none"}},
    "`error_frame: world`": {"mpc": {"error_frame": "world"}},
    "heading weight 50 (`Q: [100, 500, 50]`)": {"mpc": {"Q": [100, 500, 50]}},
    "`speed_weights: [0, 0]`": {"mpc": {"speed_weights": [0, 0]}},
    "`terminal_weights: [1000, 1000, 100, 10, 100]`": {
        "mpc": {"terminal_weights": [1000, 1000, 100, 10, 100]}
    },
    "`sqp_iterations: 3`": {"mpc": {"sqp_iterations": 3}},
    "`information: positions`": {"formation": {"information": "positions"}},
    "`approach: null`": {"formation": {"approach": None}},
    "`slot_heading: leader`": {"formation": {"slot_heading": "leader"}},
}


def load(name: str, override: dict | None = None) -> Scenario:
    """Gallery scenario ``name`` with the sections' fields of ``override`` replaced."""
    scenario, _ = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    if not override:
        return scenario
    data = scenario.model_dump()
    for section, fields in override.items():
        data[section].update(fields)
    return Scenario.model_validate(data)


def run(name: str, override: dict | None = None) -> dict:
    """One gallery scenario run to its end: its verdict, peaks and trajectories."""
    scenario = load(name, override)
    loop = ClosedLoop(scenario)
    tracker = VerdictTracker(
        [f.name for f in scenario.formation.followers],
        scenario.formation.tolerance.to_tolerance(),
    )
    states, torques, end = [], [], 0.0
    start = time.perf_counter()
    for record in loop.run():
        tracker.add_step(record)
        states.append([r.state for r in record.robots])
        torques.append([r.torque for r in record.robots])
        end = record.time
    wall = time.perf_counter() - start
    states, torques = np.array(states), np.array(torques)
    verdict = tracker.verdict(end)
    settled = [v.settled_at_s for v in verdict.robots.values()]
    return {
        "name": name,
        "robots": len(loop.agents),
        "duration": scenario.simulation.duration,
        "reached": verdict.reached,
        "settled": None if None in settled else max(settled),
        "torque": float(np.max(np.abs(torques))),
        "omega": float(np.max(np.abs(states[:, :, 4]))),
        "speed": float(np.min(states[:, :, 3])),
        "wall": wall,
        "xy": states[:, :, :2],
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| scenario | robots | duration (s) | reached | settled at (s) | peak torque (N·m) | "
        "peak \\|omega\\| (rad/s) | lowest speed (m/s) | wall time (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        settled = "never" if r["settled"] is None else f"{r['settled']:.2f}"
        lines.append(
            f"| `{r['name']}` | {r['robots']} | {r['duration']:g} | "
            f"{'yes' if r['reached'] else 'NO'} | {settled} | {r['torque']:.3f} | "
            f"{r['omega']:.3f} | {r['speed']:.3f} | {r['wall']:.1f} |"
        )
    return "\n".join(lines)


def variants() -> str:
    """The table of one option changed at a time over the first four scenarios."""
    names = GALLERY[:4]
    lines = [
        "| variant (from the defaults) | " + " | ".join(f"`{n}`" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for label, override in VARIANTS.items():
        cells = []
        for name in names:
            r = run(name, override)
            settled = "not reached" if not r["reached"] else f"{r['settled']:.1f} s"
            cells.append(f"{settled}, {r['omega']:.2f}, {r['speed']:+.2f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(15, 9.5))
    for ax, r in zip(axes.flat, rows, strict=False):
        xy = r["xy"]
        for i in range(xy.shape[1]):
            color = "black" if i == 0 else None
            (line,) = ax.plot(xy[:, i, 0], xy[:, i, 1], lw=0.8 if i else 1.6, color=color)
            ax.plot(*xy[0, i], "o", ms=3, color=line.get_color())
            ax.plot(*xy[-1, i], "x", ms=4, color=line.get_color())
        settled = "never" if r["settled"] is None else f"{r['settled']:.1f} s"
        ax.set_title(
            f"{r['name']}: settled at {settled}, peak |omega| {r['omega']:.2f} rad/s",
            fontsize=10,
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    for ax in list(axes.flat)[len(rows) :]:
        ax.axis("off")
    fig.suptitle(
        "Gallery with the default controller (black: the root leader; o start, x end)",
        fontsize=12,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, help="write the trajectories' picture here")
    parser.add_argument(
        "--variants", action="store_true", help="one option changed at a time (slow)"
    )
    args = parser.parse_args(argv)
    if args.variants:
        print(variants())
        return 0
    rows = [run(name) for name in GALLERY]
    print(table(rows))
    if args.figure:
        figure(rows, args.figure)
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
