"""What comparing every pair of robots finds (numpy, quadratic in the robots): the oracle that
``formcli.model.proximity``'s grid of cells must match exactly."""

from __future__ import annotations

import math

import numpy as np


def first_least(values: np.ndarray, tie: float, axis: int | None = None) -> np.ndarray:
    """The index of the first of ``values`` within ``tie`` of their least, along ``axis``."""
    least = np.min(values, axis=axis, keepdims=axis is not None)
    return np.argmax(values <= least + tie, axis=axis)


def nearest_robots(
    points: np.ndarray, queries: np.ndarray, count: int, radius: float
) -> np.ndarray:
    """Every query's ``count`` nearest robots within ``radius`` (itself among them), nearest
    first, ties by index, ``len(points)`` for none: (r, count). Points must be finite."""
    total = len(points)
    gaps = points[queries][:, None] - points[None]
    distance = np.hypot(gaps[..., 0], gaps[..., 1])
    order = np.argsort(distance, axis=1, kind="stable")[:, :count]
    far = np.take_along_axis(distance, order, axis=1) > radius
    return np.where(far, total, order)


def closest_pairs(points: np.ndarray, radii: np.ndarray, tie: float) -> tuple:
    """Each robot's nearest centre distance (inf for none) and neighbour (-1 for none), and
    every pair ``a < b`` of finite positions, in lexicographic order, with its gap (m)."""
    n = len(points)
    a, b = np.triu_indices(n, 1)
    with np.errstate(invalid="ignore"):
        d = np.hypot(*(points[a] - points[b]).T)
    gap = d - (radii[a] + radii[b])
    full = np.full((n, n), math.inf)
    full[a, b] = d
    full[b, a] = d
    full = np.where(np.isnan(full), math.inf, full)
    nearest = first_least(full, tie, axis=1)
    nearest_d = full[np.arange(n), nearest]
    nearest = np.where(np.isinf(nearest_d), -1, nearest)
    ok = ~np.isnan(gap)
    return nearest_d, nearest, a[ok], b[ok], gap[ok]
