"""Run the gallery of scenarios/ with the default controller: the table and the picture.

    python examples/gallery.py                           # table only
    python examples/gallery.py --figure docs/figures/gallery.png
    python examples/gallery.py --variants                # one option changed at a time
    python examples/gallery.py --beyond                  # starts beyond the gallery's
    python examples/gallery.py --sample-times            # other dt, 60 steps or 3 s

Prints, per scenario, the verdict's settle time (the latest follower's ``settled_at_s``), the
peak wheel torque, the peak |omega|, the lowest speed and the wall time of the run, as the
Markdown table of docs/FORMATIONS.md; ``--figure`` draws every robot's trajectory (circles:
the start, crosses: the end). ``--variants`` runs the first four scenarios again with one
option of the defaults changed at a time (the table of docs/FORMATIONS.md that chose them):
settle time, peak |omega| (rad/s) and lowest speed (m/s) per cell. ``--sample-times`` runs
``offslot`` and a follower behind its slot at other ``dt``, with a horizon of 60 steps (the
default before it followed dt) and with the default, 3 s of steps.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from formcli.loop.closed_loop import ClosedLoop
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
    "along-track weight 100 (`Q: [100, 300, 250]`)": {"mpc": {"Q": [100, 300, 250]}},
    "heading weight 50 (`Q: [1000, 300, 50]`)": {"mpc": {"Q": [1000, 300, 50]}},
    "the weights before (`Q: [100, 500, 300]`, `speed_weights: [30, 1]`)": {
        "mpc": {"Q": [100, 500, 300], "speed_weights": [30, 1]}
    },
    "`speed_weights: [0, 0]`": {"mpc": {"speed_weights": [0, 0]}},
    "`terminal_weights: [1000, 1000, 100, 10, 100]`": {
        "mpc": {"terminal_weights": [1000, 1000, 100, 10, 100]}
    },
    "`sqp_iterations: 3`": {"mpc": {"sqp_iterations": 3}},
    "`information: positions`": {"formation": {"information": "positions"}},
    "`approach: null`": {"formation": {"approach": None}},
    "`approach.beyond_m: 0.2`": {"formation": {"approach": {"beyond_m": 0.2}}},
    "`approach.min_speed_fraction: 0`": {"formation": {"approach": {"min_speed_fraction": 0}}},
    "`slot_heading: leader`": {"formation": {"slot_heading": "leader"}},
}


def load(name: str, override: dict | None = None) -> Scenario:
    """Gallery scenario ``name`` with the sections' fields of ``override`` replaced."""
    scenario, _ = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    if not override:
        return scenario
    data = scenario.file_data()  # (an unset horizon stays unset: it follows dt)
    for section, fields in override.items():
        data[section].update(fields)
    return Scenario.model_validate(data)


def run(name: str, override: dict | None = None) -> dict:
    """One gallery scenario run to its end: its verdict, peaks and trajectories."""
    return run_scenario(load(name, override), name)


def run_scenario(scenario: Scenario, name: str) -> dict:
    """``scenario`` run to its end: its verdict, peaks and trajectories."""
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
        "top_speed": float(np.max(states[:, :, 3])),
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


def off_slot(
    along: float, across: float, heading_deg: float, speed: float, duration: float = 12.0
) -> dict:
    """Scenario data of one follower off its slot (1 m behind and 1 m to the right of a
    leader at 1 m/s on the paper's curve): ``along`` m ahead of the slot, ``across`` m to its
    left, heading ``heading_deg`` deg, at ``speed`` m/s."""
    return {
        "name": "off-slot",
        "robots": [
            {"name": "leader", "initial_state": {"x": 0.0, "speed": 1.0}},
            {
                "name": "f",
                "initial_state": {
                    "x": -1.0 + along,
                    "y": -1.0 + across,
                    "heading_deg": heading_deg,
                    "speed": speed,
                },
            },
        ],
        "formation": {
            "followers": [{"name": "f", "leader": "leader", "distance": 2**0.5, "angle_deg": 135.0}]
        },
        "leader_reference": {"type": "straight_quadratic", "speed_x": 1.0},
        "simulation": {"dt": 0.05, "duration": duration},
    }


def off_slot_column(count: int = 6) -> dict:
    """Scenario data of a column of ``count`` followers on the paper's path, each starting
    0.2 m behind and 0.3 m to the left of its slot (1 m behind the robot ahead) at 0.8 m/s."""
    robots = [{"name": "leader", "initial_state": {"x": 0.0, "speed": 0.8}}]
    followers = []
    for i in range(1, count + 1):
        robots.append(
            {"name": f"c{i}", "initial_state": {"x": -1.2 * i, "y": 0.3 * i, "speed": 0.8}}
        )
        ahead = "leader" if i == 1 else f"c{i - 1}"
        followers.append({"name": f"c{i}", "leader": ahead, "distance": 1.0, "angle_deg": 90.0})
    return {
        "name": f"column{count + 1}-off-slot",
        "robots": robots,
        "formation": {"followers": followers},
        "leader_reference": {"type": "straight_quadratic"},
        "simulation": {"dt": 0.05, "duration": 20.0},
    }


def light_follower() -> dict:
    """``off_slot(0, 1, 25, 1)`` with a follower of ``inertia: 0.3`` kg m^2 (turns 3x faster)."""
    data = off_slot(0.0, 1.0, 25.0, 1.0)
    data["robots"][1]["inertia"] = 0.3
    return data


def ending_path() -> dict:
    """The paper's wedge on a waypoint path that ends (its leader stops at the last point)."""
    scenario, _ = load_scenario(ROOT / "scenarios" / "paper.yaml")
    data = {
        "name": "ending-path",
        "robots": [r.model_dump(include={"name", "initial_state"}) for r in scenario.robots],
        "formation": {
            "convention": scenario.formation.convention,
            "followers": [f.model_dump() for f in scenario.formation.followers],
        },
        "leader_reference": {
            "type": "waypoints",
            "speed": 1.0,
            "points": [[0.0, 0.0], [10.0, 0.0]],
        },
        "simulation": {"dt": 0.05, "duration": 15.0},
    }
    return data


def pair_behind() -> dict:
    """Scenario data of a follower 2 m behind and 0.5 m beside its slot, 1 m behind a leader
    on a line at 1 m/s, for 30 s."""
    return {
        "name": "pair-behind",
        "robots": [
            {"name": "leader", "initial_state": {"speed": 1.0}},
            {"name": "f", "initial_state": {"x": -3.0, "y": 0.5, "speed": 1.0}},
        ],
        "formation": {
            "followers": [{"name": "f", "leader": "leader", "distance": 1.0, "angle_deg": 90.0}]
        },
        "leader_reference": {"type": "line", "speed": 1.0},
        "simulation": {"dt": 0.05, "duration": 30.0},
    }


def at_dt(data: dict, dt: float, mpc: dict | None = None) -> Scenario:
    """Scenario ``data`` at sample time ``dt`` (s), its duration kept, ``mpc`` fields set."""
    data = {**data, "simulation": {**data.get("simulation", {}), "dt": dt}}
    if mpc:
        data["mpc"] = {**data.get("mpc", {}), **mpc}
    return Scenario.model_validate(data)


#: ``--sample-times``: the sample times (s) and the scenarios' data.
SAMPLE_TIMES = (0.05, 0.1, 0.2, 0.5, 1.0)
SAMPLE_TIME_CASES = {
    "offslot": lambda: load("offslot").file_data(),
    "pair": pair_behind,
}


def sample_times() -> str:
    """The table of ``SAMPLE_TIME_CASES`` at ``SAMPLE_TIMES``: 60 steps, and the default."""
    lines = [
        "| scenario | `dt` (s) | default N | 60 steps at every `dt` (the default before) | "
        "the default, 3 s |",
        "|---|---|---|---|---|",
    ]
    for name, data in SAMPLE_TIME_CASES.items():
        for dt in SAMPLE_TIMES:
            cells = []
            for mpc in ({"horizon": 60}, None):
                case = data()
                if mpc and 60 * dt > case["simulation"]["duration"]:  # refused by validation
                    cells.append(f"refused ({60 * dt:g} s, longer than the run)")
                    continue
                scenario = at_dt(case, dt, mpc)
                r = run_scenario(scenario, name)
                settled = "not reached" if not r["reached"] else f"{r['settled']:.2f} s"
                cells.append(f"{settled}, {r['omega']:.2f}, {r['speed']:+.2f}")
            lines.append(
                f"| `{name}` | {dt:g} | {scenario.mpc.horizon} | " + " | ".join(cells) + " |"
            )
    return "\n".join(lines)


#: Starts beyond the gallery's (``--beyond``): label and scenario data.
BEYOND = {
    "a follower 1 m ahead of its slot (the paper's curve, leader at 1 m/s)": off_slot(1, 0, 0, 1),
    "2 m ahead of its slot": off_slot(2, 0, 0, 1),
    "2 m behind its slot": off_slot(-2, 0, 0, 1),
    "1 m ahead and 25 deg off at 0.3 m/s": off_slot(1, 0, 25, 0.3),
    "1 m to the left and 25 deg off at 0.3 m/s": off_slot(0, 1, 25, 0.3),
    "1 m to the right and -25 deg off at 2 m/s": off_slot(0, -1, -25, 2),
    "1.2 m to the left and 25 deg off at 1 m/s": off_slot(0, 1.2, 25, 1),
    "a column of 7, each 0.2 m behind and 0.3 m beside its slot at 0.8 m/s": off_slot_column(),
    "1 m to the left and 25 deg off, `inertia: 0.3` (turns 3 times faster)": light_follower(),
    "the paper's wedge on a waypoint path that ends at 10 m": ending_path(),
}


def beyond() -> str:
    """The table of the starts beyond the gallery."""
    lines = [
        "| start | reached | settled at (s) | peak \\|omega\\| (rad/s) | lowest speed (m/s) | "
        "highest speed (m/s) |",
        "|---|---|---|---|---|---|",
    ]
    for label, data in BEYOND.items():
        r = run_scenario(Scenario.model_validate(data), label)
        settled = "never" if r["settled"] is None else f"{r['settled']:.2f}"
        lines.append(
            f"| {label} | {'yes' if r['reached'] else 'NO'} | {settled} | {r['omega']:.2f} | "
            f"{r['speed']:+.2f} | {r['top_speed']:+.2f} |"
        )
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
    parser.add_argument(
        "--beyond", action="store_true", help="the starts beyond the gallery's (docs/FORMATIONS.md)"
    )
    parser.add_argument(
        "--sample-times",
        action="store_true",
        help="offslot and a follower behind its slot at other dt (docs/FORMATIONS.md)",
    )
    args = parser.parse_args(argv)
    if args.sample_times:
        print(sample_times())
        return 0
    if args.beyond:
        print(beyond())
        return 0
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
