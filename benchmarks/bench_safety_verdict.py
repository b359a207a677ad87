"""Cost of the safety verdict per robot-step, from 10 to 1000 robots.

    python benchmarks/bench_safety_verdict.py [--steps 200] [--repeats 3]

Robots on a jittered grid 1 m apart (the shipped grid formations' spacing; bodies of 0.1 m,
the default limits) and two obstacles, fed to ``formcli.safety.SafetyTracker`` in blocks of
256 steps, as ``formcli inspect`` (``summarize_file``) feeds it. Each time is
``time.perf_counter`` around ``add`` only; the best of the repeats is reported as
microseconds per robot-step. At 100 robots both ways are measured in the same run: every
pair (``ALL_PAIRS_ROBOTS`` raised) and the k-d tree, and their ratio; the tree's cost per
robot-step should stay about flat from 100 to 1000 robots (not linear in robots, as every
pair would be).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formcli import safety
from formcli.safety import Body, Obstacle, SafetyTracker

OBSTACLES = [
    Obstacle("circle", center=(3.5, 3.5), radius=0.3),
    Obstacle("wall", points=((0.0, -2.0), (20.0, -2.0)), thickness=0.2),
]


def fleet(n: int, steps: int, seed: int = 0) -> tuple:
    """``(time (k,), xy (k, n, 2), speed (k, n), omega (k, n), bodies)`` of a grid moving
    along x at 1 m/s with 0.05 m of jitter."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.array([(i % side, i // side) for i in range(n)], dtype=float)
    t = np.arange(steps) * 0.05
    xy = grid[None] + np.stack([t, 0 * t], axis=1)[:, None] + rng.normal(0, 0.05, (steps, n, 2))
    speed = 1.0 + rng.normal(0, 0.02, (steps, n))
    omega = rng.normal(0, 0.05, (steps, n))
    bodies = [Body(f"r{i}", 0.1, (-0.2, 2.0), 1.0) for i in range(n)]
    return t, xy, speed, omega, bodies


def per_robot_step_us(n: int, steps: int, repeats: int) -> float:
    t, xy, speed, omega, bodies = fleet(n, steps)
    best = np.inf
    for _ in range(repeats):
        tracker = SafetyTracker(bodies, OBSTACLES)
        start = time.perf_counter()
        for s in range(0, steps, 256):
            block = slice(s, s + 256)
            tracker.add(t[block], xy[block], speed[block], omega[block])
        best = min(best, time.perf_counter() - start)
    return best / (n * steps) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"safety verdict, {args.steps} steps, best of {args.repeats}: us per robot-step")
    for n in (10, 30, 100, 300, 1000):
        way = "every pair" if n <= safety.ALL_PAIRS_ROBOTS else "k-d tree"
        us = per_robot_step_us(n, args.steps, args.repeats)
        print(f"  {n:5d} robots ({way:10s}): {us:7.2f}")
    tree = per_robot_step_us(100, args.steps, args.repeats)
    limit = safety.ALL_PAIRS_ROBOTS
    safety.ALL_PAIRS_ROBOTS = 10_000
    try:
        every = per_robot_step_us(100, args.steps, args.repeats)
    finally:
        safety.ALL_PAIRS_ROBOTS = limit
    print(f"  100 robots: every pair {every:.2f}, k-d tree {tree:.2f} (ratio {every / tree:.2f})")


if __name__ == "__main__":
    main()
