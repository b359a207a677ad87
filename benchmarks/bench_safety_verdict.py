"""Cost of the safety verdict per robot-step, from 10 to 10,000 robots, and the grid of cells
that finds who is near whom against a k-d tree.

    python benchmarks/bench_safety_verdict.py [--steps 200] [--repeats 3]

Robots on a jittered grid 1 m apart (the shipped grid formations' spacing; bodies of 0.1 m,
the default limits) and two obstacles, fed to ``formcli.safety.SafetyTracker`` in blocks of
256 steps, as ``formcli inspect`` (``summarize_file``) feeds it. Each time is
``time.perf_counter`` around ``add`` only; the best of the repeats is reported as
microseconds per robot-step; it should stay about flat in the robots (every pair would grow
linearly). In the same run, each size is judged again with the step's pairs found by
``scipy.spatial.cKDTree`` (the verdict's search before ``formcli.model.proximity``, kept here
as the peer), and the separation rows' neighbour search (``proximity.nearest_robots``, 7
nearest within 4.5 m, every robot) is timed against ``cKDTree.query``: the ratios are
cells / tree.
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


def kd_tree_pairs(tracker: SafetyTracker, xy: np.ndarray) -> tuple:
    """``SafetyTracker._step_pairs_of`` by a k-d tree (the peer): each robot's nearest
    neighbour, then the pairs within the reach of ``proximity.closest_pairs``."""
    from scipy.spatial import cKDTree

    n = xy.shape[0]
    finite = np.all(np.isfinite(xy), axis=1)
    index = np.flatnonzero(finite)
    nearest_d, nearest = np.full(n, np.inf), np.full(n, -1, dtype=np.int64)
    points = xy[index]
    tree = cKDTree(points)
    d, idx = tree.query(points, k=min(3, index.size))
    neighbour = idx[:, 1]
    tie = d[:, 2] <= d[:, 1] + safety.TIE_M
    neighbour = np.where(tie, np.minimum(idx[:, 1], idx[:, 2]), neighbour)
    nearest_d[index], nearest[index] = d[:, 1], index[neighbour]
    radius = tracker.radius[index]
    r_max, r_min = float(radius.max()), float(radius.min())
    reach = max(2 * r_max, float(d[:, 1].min()) + 2 * (r_max - r_min)) + safety.TIE_M
    pairs = tree.query_pairs(reach, output_type="ndarray")
    a, b = index[pairs[:, 0]], index[pairs[:, 1]]
    a, b = np.minimum(a, b), np.maximum(a, b)
    order = np.lexsort((b, a))
    a, b = a[order], b[order]
    gap = np.hypot(*(xy[a] - xy[b]).T) - (tracker.radius[a] + tracker.radius[b])
    return nearest_d, nearest, a, b, gap


def nearest_us(n: int, repeats: int) -> tuple[float, float]:
    """The neighbour search of one step of ``n`` robots, us per robot: cells, k-d tree."""
    from scipy.spatial import cKDTree

    from formcli.model.proximity import nearest_robots

    _, xy, _, _, _ = fleet(n, 1)
    points = np.ascontiguousarray(xy[0] * 2.0)  # (the benchmark grids' 2 m spacing)
    queries = np.arange(n)
    cells = tree = np.inf
    for _ in range(repeats * 5):
        start = time.perf_counter()
        nearest_robots(points, queries, min(7, n), 4.5)
        cells = min(cells, time.perf_counter() - start)
        start = time.perf_counter()
        cKDTree(points).query(points, k=min(7, n), distance_upper_bound=4.5)
        tree = min(tree, time.perf_counter() - start)
    return cells / n * 1e6, tree / n * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"safety verdict, {args.steps} steps, best of {args.repeats}: us per robot-step")
    search = SafetyTracker._step_pairs_of
    for n in (10, 30, 100, 300, 1000, 10000):
        steps = args.steps if n <= 1000 else max(4, args.steps // 20)
        cells = per_robot_step_us(n, steps, args.repeats)
        SafetyTracker._step_pairs_of = kd_tree_pairs  # type: ignore[method-assign]
        try:
            tree = per_robot_step_us(n, steps, args.repeats)
        finally:
            SafetyTracker._step_pairs_of = search  # type: ignore[method-assign]
        print(
            f"  {n:5d} robots: grid of cells {cells:7.2f}, k-d tree {tree:7.2f} "
            f"(ratio {cells / tree:.2f})"
        )
    print("neighbour search of a step (7 within 4.5 m, robots 2 m apart): us per robot")
    for n in (100, 1000, 10000):
        cells, tree = nearest_us(n, args.repeats)
        print(
            f"  {n:5d} robots: grid of cells {cells:6.3f}, k-d tree {tree:6.3f} "
            f"(ratio {cells / tree:.2f})"
        )


if __name__ == "__main__":
    main()
