"""The closed loop's per-step parts on one step of a fleet, and the recorded step as a whole,
in CPU microseconds per robot (issue 22, goal 2: where a robot-step's time goes).

    python benchmarks/bench_step_parts.py                 # grids of 100 and 1,000 followers
    python benchmarks/bench_step_parts.py --sizes 3000 --reps 5
    PYTHONPATH=/path/to/older/tree python benchmarks/bench_step_parts.py   # the same, older code

A grid of ``bench_fleet.write_grid`` (the defaults: the safety rows on, the fleet log) runs
``WARM`` recorded steps; the arguments of the step's last call of each part are kept, and
each part is then called again on them ``--reps`` times, five times over; printed is the
best of the five, CPU time (``time.process_time``) divided by the calls and the robots
(leader included):

- ``predict_many``: every robot's QP (``mpc.predict_many``), of which ``step_qps`` (the
  compiled rollout, cost, torque and increment rows) and ``_with_rows`` (the output and
  safety rows, ``E`` assembled), of which ``blocks`` (``StepSafety.blocks``: the compiled
  speed, turn-rate and separation rows);
- ``FleetSafety.step``: the separation rows' inputs (the neighbours, their predicted
  positions, the distances to keep), of which ``_nearest`` (the neighbours' search,
  ``proximity.nearest_robots``; a k-d tree before it);
- ``recorded step``: ``RunRecorder.step`` as a whole (every QP, the solver, the plants, the
  verdicts, the log's writer), ``--steps`` steps after the warm ones.

Each size runs in a process of its own. On a shared machine the figures vary by tens of per
cent between runs: compare two trees by runs alternated in one session.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "examples"))

WARM = 4
"""Recorded steps before the parts' arguments are kept."""

PARTS = (
    ("predict_many", "mpc", "predict_many"),
    ("step_qps", "mpc", "step_qps"),
    ("_with_rows", "mpc", "_with_rows"),
    ("blocks", "StepSafety", "blocks"),
    ("FleetSafety.step", "FleetSafety", "step"),
    ("_nearest", "avoidance", "_nearest"),
)
"""(label, owner, attribute) of each part timed."""


def one(followers: int, reps: int, steps: int) -> str:
    """One grid's line, in this process."""
    import bench_fleet

    import formcli.loop.closed_loop as closed_loop
    from formcli.log.epoch import run_epoch_ns
    from formcli.log.recording import RunRecorder
    from formcli.log.run_info import run_info
    from formcli.log.writer import RunLogWriter
    from formcli.model import avoidance, mpc
    from formcli.scenario import read_scenario

    owners = {
        "mpc": mpc,
        "avoidance": avoidance,
        "StepSafety": avoidance.StepSafety,
        "FleetSafety": avoidance.FleetSafety,
    }
    kept: dict[str, tuple] = {}  # label -> the last call's (args, kwargs)
    originals = {}  # label -> the function itself

    def keeping(label: str, function):
        def call(*args, **kwargs):
            kept[label] = (args, kwargs)
            return function(*args, **kwargs)

        return call

    for label, owner, name in PARTS:
        function = getattr(owners[owner], name)
        setattr(owners[owner], name, keeping(label, function))
        originals[label] = function
    closed_loop.predict_many = mpc.predict_many  # (imported by name there)
    with tempfile.TemporaryDirectory() as folder:
        path = bench_fleet.write_grid(Path(folder), followers, True, 60.0, "fleet")
        file = read_scenario(path, check_solvers=True)
        loop = closed_loop.ClosedLoop(file.scenario)
        info = run_info(file.scenario, file.text, file.path, loop, WARM + 6 * steps)
        writer = RunLogWriter(path.with_suffix(".mcap"), info, False, epoch_ns=run_epoch_ns())
        recorder = RunRecorder(loop, writer)
        for _ in range(WARM):
            recorder.step()
        robots = len(loop.agents)
        figures = []
        for label, _, _ in PARTS:
            if label not in kept:
                figures.append(f"{label} -")
                continue
            function, (args, kwargs) = originals[label], kept[label]
            best = []
            for _ in range(5):
                start = time.process_time()
                for _ in range(reps):
                    function(*args, **kwargs)
                best.append((time.process_time() - start) / reps / robots * 1e6)
            figures.append(f"{label} {min(best):.2f}")
        whole = []
        for _ in range(5):
            start = time.process_time()
            for _ in range(steps):
                recorder.step()
            whole.append((time.process_time() - start) / steps / robots * 1e6)
        figures.append(f"recorded step {min(whole):.1f}")
        recorder.close("completed")
    return f"{robots:>6} robots: " + ", ".join(figures) + " (CPU us per robot, best of 5)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sizes", default="100,1000", help="followers of each grid (100, 1000, 3000 or 10000)"
    )
    parser.add_argument(
        "--reps",
        type=int,
        default=0,
        help="calls of each part per timing (default: 20,000 robots' worth)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=0,
        help="recorded steps per timing (default: 5,000 robots' worth)",
    )
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        print(one(args.one, args.reps, args.steps), flush=True)
        return
    from machine import cpu, load

    print(f"machine: {cpu()}{load()}")
    for size in (int(s) for s in args.sizes.split(",")):
        reps = args.reps or max(1, 20_000 // size)
        steps = args.steps or max(1, 5_000 // size)
        command = [sys.executable, __file__, "--one", str(size), "--reps", str(reps)]
        subprocess.run([*command, "--steps", str(steps)], check=True)


if __name__ == "__main__":
    main()
