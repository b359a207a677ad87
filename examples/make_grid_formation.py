"""Write a many-robot scenario: a leader and a grid of followers in a two-level tree.

The followers stand in ``rows`` x ``columns`` slots behind the leader, 2 m apart. The first
row follows the leader; every other robot follows the first-row robot of its column (a tree
of depth two, so that no follower is more than two hops from the leader: long chains of
position-only followers amplify the leader's transients). Slots are written in the lateral
convention (distance and angle from the leader's left axis). Every robot starts in its slot
at 0.85 m/s, as in ``scenarios/paper.yaml``, and the leader marches along a straight line
at 1 m/s. (With the paper's controller, on the paper's curve, followers 10-20 m from their
leader see their slot swing sideways as the leader turns and spin; ``--curve`` writes that
curve with the default controller, which holds it: docs/FORMATIONS.md.)

    python examples/make_grid_formation.py 10 10 scenarios/grid100.yaml
    python examples/make_grid_formation.py 3 4 -      # to standard output
    python examples/make_grid_formation.py 10 10 scenarios/grid100-curve.yaml --curve
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

SPACING = 2.0  # m


def _slot(dx: float, dy: float) -> tuple[float, float]:
    """(distance m, angle deg) of body-frame offset (dx, dy) in the lateral convention."""
    return float(np.hypot(dx, dy)), float(np.degrees(np.arctan2(-dx, dy)))


def grid_formation(rows: int, columns: int, duration: float = 10.0, curve: bool = False) -> dict:
    """Scenario dict with ``rows * columns`` followers.

    ``curve=False``: a straight line with the paper's controller (``scenarios/paper.yaml``'s
    ``mpc`` and formation information). ``curve=True``: the paper's curve with the default
    controller (no ``mpc`` section).
    """
    paper = yaml.safe_load((Path(__file__).parents[1] / "scenarios" / "paper.yaml").read_text())
    robots = [{"name": "leader", "initial_state": paper["robots"][0]["initial_state"]}]
    links = []
    for col in range(columns):
        dy = SPACING * (col - (columns - 1) / 2)
        head = f"r01c{col + 1:02d}"
        for row in range(rows):
            name = f"r{row + 1:02d}c{col + 1:02d}"
            dx = -SPACING * (row + 1)
            state = {"x": dx, "y": dy, "speed": 0.85}
            robots.append({"name": name, "initial_state": state})
            if row == 0:
                distance, angle = _slot(dx, dy)
                leader = "leader"
            else:
                distance, angle = _slot(-SPACING * row, 0.0)
                leader = head
            links.append(
                {
                    "name": name,
                    "leader": leader,
                    "distance": round(distance, 6),
                    "angle_deg": round(angle, 6),
                }
            )
    simulation = {"dt": paper["simulation"]["dt"], "duration": duration}
    if curve:
        return {
            "name": f"grid{rows * columns}-curve",
            "description": f"A leader and {rows} x {columns} followers in a two-level tree on "
            "the paper's curve, with the default controller.",
            "robots": robots,
            "formation": {"convention": "lateral", "followers": links},
            "leader_reference": {"type": "straight_quadratic"},
            "simulation": simulation,
        }
    pinned = ("information", "approach", "slot_heading")
    return {
        "name": f"grid{rows * columns}",
        "description": f"A leader and {rows} x {columns} followers in a two-level tree.",
        "robots": robots,
        "formation": {
            "convention": "lateral",
            **{key: paper["formation"][key] for key in pinned},
            "followers": links,
        },
        "leader_reference": {"type": "line", "start": [0.0, 0.0], "heading_deg": 0.0, "speed": 1.0},
        "mpc": paper["mpc"],
        "simulation": simulation,
        "solver": {"name": "sdn"},
    }


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, found {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, found {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="make_grid_formation.py",
        description="Write a scenario of a leader and ROWS x COLUMNS followers in a two-level "
        "tree (first row follows the leader, every other robot the first-row robot of its "
        "column), on a straight line.",
    )
    parser.add_argument("rows", type=_positive, help="rows of followers behind the leader")
    parser.add_argument("columns", type=_positive, help="followers per row")
    parser.add_argument("out", help="scenario YAML file to write, or - for standard output")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time in s (default: 10, 12 with --curve)",
    )
    parser.add_argument(
        "--curve",
        action="store_true",
        help="the paper's curve with the default controller (no mpc section) instead of a "
        "straight line with the paper's controller",
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.duration is None:
        args.duration = 12.0 if args.curve else 10.0
    if not args.duration > 0:
        parser.error(f"--duration must be > 0, found {args.duration:g}")
    flag = " --curve" if args.curve else ""
    header = (
        f"# Generated by examples/make_grid_formation.py {args.rows} {args.columns}{flag}; "
        "edit that.\n"
    )
    text = header + yaml.safe_dump(
        grid_formation(args.rows, args.columns, args.duration, curve=args.curve), sort_keys=False
    )
    if args.out == "-":
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    if out.exists() and not args.force:
        parser.error(f"{out} exists; pass --force to overwrite it")
    if not out.parent.is_dir():
        parser.error(f"the directory {out.parent} does not exist; create it first")
    out.write_text(text)
    print(out, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
