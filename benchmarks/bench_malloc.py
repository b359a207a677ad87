"""What ``formcli.memory.keep_freed_memory`` saves: the recorded loop of grid fleets run with
and without it, alternated, in processes of their own (``bench_fleet.py --one``).

    python benchmarks/bench_malloc.py                          # 100, 1,000, 3,000 robots
    python benchmarks/bench_malloc.py --sizes 1000,10000 --repeats 3

For each size and layout (the defaults, ``avoid_robots`` on; the per-robot and the fleet log),
``--repeats`` pairs of runs, the pair's order alternating; each run times the steps of
``bench_fleet.one`` (at least 30,000 robot-steps, 3 at 10,000 robots) and counts the minor
page faults of those steps. Prints CPU µs per robot-step (median of the runs) both ways, their
ratio (kept / glibc's defaults: the median of the pairs' ratios, so that a pair shares the
machine's load) and the faults a step.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_fleet  # noqa: E402
from machine import cpu, load  # noqa: E402


def run(path: Path, steps: int, kept: bool) -> dict:
    """One ``bench_fleet --one`` run, with or without ``keep_freed_memory``."""
    if kept:
        os.environ.pop(bench_fleet.GLIBC_DEFAULTS, None)
    else:
        os.environ[bench_fleet.GLIBC_DEFAULTS] = "1"
    row = bench_fleet._child("--one", path, steps, 0)
    assert row["kept_freed_memory"] is kept, "the run did not do as asked"
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100,1000,3000", help="followers, of bench_fleet.GRIDS")
    parser.add_argument("--repeats", type=int, default=3, help="pairs of runs per case")
    args = parser.parse_args()
    print(f"machine: {cpu()}{load()}")
    print("robots  layout     kept (us)  defaults (us)  ratio  faults a step: kept / defaults")
    with tempfile.TemporaryDirectory(prefix="bench-malloc-") as tmp:
        for n in map(int, args.sizes.split(",")):
            for layout in ("per_robot", "fleet"):
                path = bench_fleet.write_grid(Path(tmp), n, True, 10.0, layout)
                steps = max(3, 30000 // n)
                rows: dict[bool, list[dict]] = {True: [], False: []}
                ratios = []
                for i in range(args.repeats):
                    order = (True, False) if i % 2 == 0 else (False, True)
                    pair = {kept: run(path, steps, kept) for kept in order}
                    for kept, row in pair.items():
                        rows[kept].append(row)
                    ratios.append(
                        pair[True]["cpu_us_per_robot_step"] / pair[False]["cpu_us_per_robot_step"]
                    )

                us = {
                    k: statistics.median(r["cpu_us_per_robot_step"] for r in v)
                    for k, v in rows.items()
                }
                faults = {
                    k: statistics.median(r["faults_per_step"] for r in v) for k, v in rows.items()
                }
                print(
                    f"{rows[True][0]['robots']:6d}  {layout:9s}  {us[True]:9.1f}  "
                    f"{us[False]:13.1f}  {statistics.median(ratios):5.2f}  "
                    f"{faults[True]:.0f} / {faults[False]:.0f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
