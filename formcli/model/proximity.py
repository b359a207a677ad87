"""Which robots are near each other, found through a grid of cells (compiled kernels).

Two searches a step, both on the robots' positions (m) in the plane:

- :func:`nearest_robots`, the separation rows' neighbours (``avoidance.FleetSafety``): each
  robot's ``count`` nearest robots within a radius, itself among them;
- :func:`closest_pairs`, the safety verdict's (``safety.SafetyTracker``): each robot's
  nearest neighbour, and the pairs close enough to overlap or to hold the smallest gap.

Both give exactly what comparing every pair gives (the same distances, libm's ``hypot`` of
the coordinates' differences, and the same ties: the lower index first), in time linear in
the robots: the points are sorted into square cells and a robot looks only at the cells
around its own. The cells are found through a hash table of the occupied ones, so robots
spread over kilometres cost no more than a compact formation. A position that is not finite
is no robot's neighbour and has none.

Compiled at install with the other kernels (``formcli.compiled.aot``).
"""

from __future__ import annotations

import math

import numpy as np

from formcli.compiled import aot
from formcli.model.rollout import njit

_MAX_CELLS_ACROSS = 1e9
"""At most this many cells along an axis (the cells' integer coordinates stay exact)."""

_SCREEN = 1.0 + 1e-9
"""A gap whose ``hypot`` is at most ``d`` has a sum of squares at most ``d * d`` give or take
rounding (far less than this factor): the sum, cheap, screens the candidates; the ``hypot``
decides. (inf * inf * _SCREEN is inf: before a first candidate, every one passes.)"""

_EMPTY = -1
"""A free slot of the cells' hash table."""

_MAX_RINGS = 4
"""``nearest_robots``'s cells are at least the radius over this wide: at most this many rings
of cells around a robot's own (81 cells) hold every point within the radius."""


@njit(cache=True, inline="always")
def _cells(points: np.ndarray, usable: np.ndarray, size: float) -> tuple:  # pragma: no cover
    """The usable points sorted into square cells of side ``size`` (m, or larger when the
    points span more than ``_MAX_CELLS_ACROSS`` such cells).

    Returns ``(side, cx, cy, order, table, first, last, across)``: the cells' side; each
    point's cell (``cx``, ``cy``, -1 for an unusable point); the usable
    points in cell order; the hash table of the occupied cells (a cell's key at its slot,
    ``_EMPTY`` for none) and, per slot, the range ``order[first:last]`` of its points;
    ``across``, the cells along y (keys are ``cx * across + cy``).
    """
    count = points.shape[0]
    x0, y0, x1, y1 = math.inf, math.inf, -math.inf, -math.inf
    for i in range(count):
        if usable[i]:
            x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
            y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    side = size
    if x1 >= x0:
        side = max(side, (x1 - x0) / _MAX_CELLS_ACROSS, (y1 - y0) / _MAX_CELLS_ACROSS)
    else:
        x0 = y0 = y1 = 0.0
    across = np.int64((y1 - y0) / side) + 1
    cx = np.full(count, -1, np.int64)
    cy = np.full(count, -1, np.int64)
    keys = np.empty(count, np.int64)
    used = 0
    for i in range(count):
        if usable[i]:
            cx[i] = np.int64((points[i, 0] - x0) / side)
            cy[i] = np.int64((points[i, 1] - y0) / side)
            keys[used] = cx[i] * across + cy[i]
            used += 1
    index = np.empty(used, np.int64)
    used = 0
    for i in range(count):
        if usable[i]:
            index[used] = i
            used += 1
    sorting = np.argsort(keys[:used], kind="mergesort")
    order = index[sorting]
    slots = 4
    while slots < 2 * used:
        slots *= 2
    table = np.full(slots, _EMPTY, np.int64)
    first = np.zeros(slots, np.int64)
    last = np.zeros(slots, np.int64)
    start = 0
    while start < used:
        key = keys[sorting[start]]
        end = start + 1
        while end < used and keys[sorting[end]] == key:
            end += 1
        slot = _slot(table, key)
        table[slot], first[slot], last[slot] = key, start, end
        start = end
    return side, cx, cy, order, table, first, last, across


@njit(cache=True, inline="always")
def _slot(table: np.ndarray, key: np.int64) -> np.int64:  # pragma: no cover - compiled
    """The slot of ``key`` in the hash table (open addressing, linear probing): its own, or
    the free one where it would go."""
    mask = table.size - 1
    slot = (np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(40)
    slot = np.int64(slot) & mask
    while table[slot] != _EMPTY and table[slot] != key:
        slot = (slot + 1) & mask
    return slot


@njit(cache=True)
def nearest_robots(
    points: np.ndarray, queries: np.ndarray, count: int, radius: float
) -> np.ndarray:  # pragma: no cover - compiled
    """The ``count`` robots nearest to each of ``queries`` within ``radius`` (m, at most),
    the robot itself among them, nearest first and ties by index.

    Parameters
    ----------
    points : ndarray, shape (R, 2)
        Every robot's position (m).
    queries : ndarray of int, shape (r,)
        The robots whose neighbours are wanted.
    count : int
        Robots per query (at most R).
    radius : float
        Search radius (m), finite and positive.

    Returns
    -------
    ndarray of int, shape (r, count)
        Robot indices; R where fewer are that near (``scipy.spatial.cKDTree.query``'s
        convention), and R throughout the row of a query whose position is not finite.
    """
    total = points.shape[0]
    usable = np.empty(total, np.bool_)
    used = 0
    x0, y0, x1, y1 = math.inf, math.inf, -math.inf, -math.inf
    for i in range(total):
        usable[i] = math.isfinite(points[i, 0]) and math.isfinite(points[i, 1])
        if usable[i]:
            used += 1
            x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
            y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    # Cells about as wide as the disc that holds ``count`` robots at the fleet's spacing (the
    # area's share of one robot), between a quarter of the radius and the radius: the rings
    # around a robot are searched nearest first and the search stops once its ``count``
    # nearest are known, so a dense fleet looks at a few cells, not at every robot within
    # the radius (8 m cells held 150 robots of a 2 m grid to find 7).
    size = radius
    if used > 1 and x1 > x0 and y1 > y0:
        spacing = math.sqrt((x1 - x0) * (y1 - y0) / used)
        size = min(radius, max(radius / _MAX_RINGS, spacing * math.sqrt(count)))
    side, cx, cy, order, table, first, last, across = _cells(points, usable, size)
    out = np.full((queries.size, count), total, np.int64)
    best_d = np.empty(count)
    rings = np.int64(math.ceil(radius / side))
    screen = radius * radius * _SCREEN
    for q in range(queries.size):
        me = queries[q]
        if not usable[me]:
            continue
        kept = 0
        px, py = points[me, 0], points[me, 1]
        for ring in range(rings + 1):
            # after rings 0..ring - 1 every point not yet seen is at least (ring - 1) cells'
            # sides away (less a rounding of the cell's index): farther than the farthest
            # kept, it can neither enter nor tie
            if kept == count and (ring - 1) * side * (1.0 - 1e-9) > best_d[count - 1]:
                break
            for ix in range(cx[me] - ring, cx[me] + ring + 1):
                if ix < 0:
                    continue
                edge = ix == cx[me] - ring or ix == cx[me] + ring
                for iy in range(cy[me] - ring, cy[me] + ring + 1, 1 if edge else max(1, 2 * ring)):
                    if iy < 0 or iy >= across:
                        continue
                    slot = _slot(table, ix * across + iy)
                    if table[slot] == _EMPTY:
                        continue
                    for e in range(first[slot], last[slot]):
                        j = order[e]
                        gx, gy = px - points[j, 0], py - points[j, 1]
                        squares = gx * gx + gy * gy
                        if squares > screen:
                            continue
                        if kept == count and squares > best_d[count - 1] ** 2 * _SCREEN:
                            continue  # (farther than the farthest kept)
                        d = math.hypot(gx, gy)
                        if d > radius:
                            continue
                        # insert (d, j) into the sorted best list of ``kept`` entries
                        at = kept
                        while at > 0 and (
                            best_d[at - 1] > d or (best_d[at - 1] == d and out[q, at - 1] > j)
                        ):
                            if at < count:
                                best_d[at], out[q, at] = best_d[at - 1], out[q, at - 1]
                            at -= 1
                        if at < count:
                            best_d[at], out[q, at] = d, j
                            kept = min(kept + 1, count)
    return out


@njit(cache=True)
def closest_pairs(points: np.ndarray, radii: np.ndarray, tie: float) -> tuple:  # pragma: no cover
    """Each robot's nearest neighbour, and the pairs close enough to overlap or to hold the
    smallest gap between bodies, as comparing every pair finds them.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Positions (m).
    radii : ndarray, shape (n,)
        Body radii (m).
    tie : float
        Distances within this of each other are a tie, which goes to the lower index (m).

    Returns
    -------
    nearest_d : ndarray, shape (n,)
        Centre distance to the nearest other robot (m); inf without one (an unusable
        position, or no other robot with a finite one).
    nearest : ndarray of int, shape (n,)
        The lowest index whose distance is within ``tie`` of ``nearest_d``; -1 without one.
    a, b : ndarray of int, shape (m,)
        The pairs ``a < b`` whose centres are at most ``reach + tie`` apart, in
        lexicographic order, where ``reach = max(2 r_max, d* + 2 (r_max - r_min))`` and
        ``d*`` the least of ``nearest_d``: every pair that overlaps, and every pair whose
        gap is within ``tie`` of the least (a farther pair's gap exceeds the nearest
        pair's, ``d* - 2 r_min``, by more than ``tie``).
    gap : ndarray, shape (m,)
        ``hypot(p_a - p_b) - (r_a + r_b)`` (m).
    """
    n = points.shape[0]
    usable = np.empty(n, np.bool_)
    used = 0
    r_max, r_min = 0.0, math.inf
    x0, y0, x1, y1 = math.inf, math.inf, -math.inf, -math.inf
    for i in range(n):
        usable[i] = math.isfinite(points[i, 0]) and math.isfinite(points[i, 1])
        if usable[i]:
            used += 1
            r_max, r_min = max(r_max, radii[i]), min(r_min, radii[i])
            x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
            y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    nearest_d = np.full(n, math.inf)
    nearest = np.full(n, -1, np.int64)
    if used < 2:
        empty = np.zeros(0, np.int64)
        return nearest_d, nearest, empty, empty.copy(), np.zeros(0)
    # cells about as wide as the robots' spacing (the area's share of one robot), and no
    # narrower than a body: a robot's nearest neighbour is then a ring or two away
    width, height = x1 - x0, y1 - y0
    area = width * height
    spacing = math.sqrt(area / used) if area > 0.0 else max(width, height) / used
    size = max(spacing, 2.0 * r_max)
    if not size > 0.0:
        size = 1.0
    side, cx, cy, order, table, first, last, across = _cells(points, usable, size)
    widest = max(np.max(cx), np.max(cy)) + 1  # rings beyond it hold no point
    for i in range(n):
        if not usable[i]:
            continue
        px, py = points[i, 0], points[i, 1]
        least = math.inf
        ring = 0
        probed = 0
        # after rings 0..k - 1, every point not yet seen is more than k - 1 cells' sides
        # away; a robot far from the others (more cells to look at than there are robots)
        # compares every robot instead
        while ring <= widest and not (ring - 1) * side * (1.0 - 1e-9) > least + tie:
            probed += max(1, 8 * ring)
            if probed > used:
                ring = -1
                break
            for ix in range(cx[i] - ring, cx[i] + ring + 1):
                edge = ix == cx[i] - ring or ix == cx[i] + ring
                step = 1 if edge else 2 * ring
                for iy in range(cy[i] - ring, cy[i] + ring + 1, max(step, 1)):
                    if ix < 0 or iy < 0 or iy >= across:
                        continue
                    slot = _slot(table, ix * across + iy)
                    if table[slot] == _EMPTY:
                        continue
                    for e in range(first[slot], last[slot]):
                        j = order[e]
                        gx, gy = px - points[j, 0], py - points[j, 1]
                        if j != i and gx * gx + gy * gy <= least * least * _SCREEN:
                            least = min(least, math.hypot(gx, gy))
            ring += 1
        pick = n
        if ring < 0:  # every robot
            for j in range(n):
                if usable[j] and j != i:
                    least = min(least, math.hypot(px - points[j, 0], py - points[j, 1]))
            for j in range(n):
                if usable[j] and j != i:
                    if math.hypot(px - points[j, 0], py - points[j, 1]) <= least + tie:
                        pick = j
                        break
        else:  # the rings seen hold every point within least + tie
            within = least + tie
            seen = ring - 1
            for ix in range(cx[i] - seen, cx[i] + seen + 1):
                for iy in range(cy[i] - seen, cy[i] + seen + 1):
                    if ix < 0 or iy < 0 or iy >= across:
                        continue
                    slot = _slot(table, ix * across + iy)
                    if table[slot] == _EMPTY:
                        continue
                    for e in range(first[slot], last[slot]):
                        j = order[e]
                        if j != i and j < pick:
                            gx, gy = px - points[j, 0], py - points[j, 1]
                            if gx * gx + gy * gy <= within * within * _SCREEN:
                                if math.hypot(gx, gy) <= within:
                                    pick = j
        nearest_d[i] = least
        nearest[i] = pick if pick < n else -1
    d_min = math.inf
    for i in range(n):
        d_min = min(d_min, nearest_d[i])
    reach_m = max(2.0 * r_max, d_min + 2.0 * (r_max - r_min)) + tie
    rings = np.int64(math.ceil(reach_m / side))
    capacity = max(16, n)
    a = np.empty(capacity, np.int64)
    b = np.empty(capacity, np.int64)
    gap = np.empty(capacity)
    pairs = 0
    for i in range(n):
        if not usable[i]:
            continue
        px, py = points[i, 0], points[i, 1]
        start = pairs
        for ix in range(cx[i] - rings, cx[i] + rings + 1):
            if ix < 0:
                continue
            for iy in range(cy[i] - rings, cy[i] + rings + 1):
                if iy < 0 or iy >= across:
                    continue
                slot = _slot(table, ix * across + iy)
                if table[slot] == _EMPTY:
                    continue
                for e in range(first[slot], last[slot]):
                    j = order[e]
                    if j <= i:
                        continue
                    gx, gy = px - points[j, 0], py - points[j, 1]
                    if gx * gx + gy * gy > reach_m * reach_m * _SCREEN:
                        continue
                    d = math.hypot(gx, gy)
                    if d > reach_m:
                        continue
                    if pairs == capacity:
                        capacity *= 2
                        a, b, gap = _grown(a, capacity), _grown(b, capacity), _grown(gap, capacity)
                    # insert j into this robot's pairs, kept in the order of j
                    at = pairs
                    while at > start and b[at - 1] > j:
                        b[at], gap[at] = b[at - 1], gap[at - 1]
                        at -= 1
                    a[pairs] = i
                    b[at], gap[at] = j, d - (radii[i] + radii[j])
                    pairs += 1
    return nearest_d, nearest, a[:pairs].copy(), b[:pairs].copy(), gap[:pairs].copy()


@njit(cache=True)
def _grown(values: np.ndarray, capacity: int) -> np.ndarray:  # pragma: no cover - compiled
    """``values`` copied into an array of ``capacity`` entries (the first ones)."""
    out = np.empty(capacity, values.dtype)
    out[: values.size] = values
    return out


if aot.load() is not None:
    aot.bind(globals(), __name__)
