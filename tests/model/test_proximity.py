"""``formcli.model.proximity``: the grid of cells finds exactly what comparing every pair finds
(``tests/all_pairs.py``), on the positions where a search of cells goes wrong if it can:
lattices (exact ties), clusters kilometres apart (sparse cells), a robot far from the rest
(its rings give way to every robot), positions that are not finite, coincident robots."""

from __future__ import annotations

import math

import all_pairs
import numpy as np
import pytest

from formcli.model.proximity import closest_pairs, nearest_robots
from formcli.safety import TIE_M


def _lattice(n: int, spacing: float = 2.0) -> np.ndarray:
    side = math.ceil(math.sqrt(n))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), axis=-1).reshape(-1, 2)
    return grid[:n].astype(float) * spacing


def _positions(kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    if kind == "uniform":
        return rng.uniform(-10.0, 10.0, (n, 2))
    if kind == "lattice":
        return _lattice(n)
    if kind == "clusters":  # two clusters 5 km apart
        return rng.normal(0.0, 1.0, (n, 2)) + rng.integers(0, 2, (n, 1)) * 5000.0
    if kind == "outlier":
        xy = rng.uniform(0.0, 5.0, (n, 2))
        xy[0] = (900.0, -700.0)
        return xy
    if kind == "coincident":
        xy = rng.uniform(0.0, 3.0, (n, 2))
        xy[1::3] = xy[0]
        return xy
    raise AssertionError(kind)


KINDS = ["uniform", "lattice", "clusters", "outlier", "coincident"]


def _cases(kinds: list[str], trials: int, seed: int):
    rng = np.random.default_rng(seed)
    for kind in kinds:
        for trial in range(trials):
            n = int(rng.integers(2, 90))
            radii = rng.uniform(0.05, 0.5, n) if trial % 2 else np.full(n, 0.2)
            yield kind, _positions(kind, n, rng), radii


@pytest.mark.parametrize("kind", KINDS)
def test_the_nearest_robots_are_those_of_every_pair(kind):
    for _, points, _ in _cases([kind], 12, seed=KINDS.index(kind)):
        queries = np.arange(len(points))[:: 1 + len(points) % 3].copy()
        for count, radius in ((7, 3.0), (3, 1.0), (40, 100.0), (1, 0.5)):
            count = min(count, len(points))
            found = nearest_robots(points, queries, count, radius)
            expected = all_pairs.nearest_robots(points, queries, count, radius)
            np.testing.assert_array_equal(found, expected)


def test_lattice_ties_go_to_the_lower_index():
    """On a lattice the four nearest are at one distance: the lower indices are kept."""
    points = _lattice(25)  # 5 x 5, 2 m apart
    found = nearest_robots(points, np.array([12]), 3, 2.5)
    assert found.tolist() == [[12, 7, 11]]  # itself, then two of 7, 11, 13, 17


def test_a_position_that_is_not_finite_has_no_neighbours_and_is_none():
    points = np.array([[0.0, 0.0], [np.nan, 0.0], [0.5, 0.0], [0.0, np.inf]])
    found = nearest_robots(points, np.arange(4), 4, 10.0)
    assert found.tolist() == [[0, 2, 4, 4], [4, 4, 4, 4], [2, 0, 4, 4], [4, 4, 4, 4]]


@pytest.mark.parametrize("kind", KINDS)
def test_the_closest_pairs_are_those_of_every_pair(kind):
    for _, points, radii in _cases([kind], 12, seed=10 + KINDS.index(kind)):
        if kind == "uniform":
            points[::11] = np.nan
        _check_pairs(points, radii)


def test_fleets_of_thousands_match_every_pair():
    rng = np.random.default_rng(4)
    jittered = _lattice(1600) + rng.normal(0.0, 0.01, (1600, 2))
    for points in (jittered, rng.uniform(0.0, 80.0, (1600, 2))):
        radii = np.full(len(points), 0.2)
        _check_pairs(points, radii)
        queries = np.arange(len(points))
        np.testing.assert_array_equal(
            nearest_robots(points, queries, 7, 4.5),
            all_pairs.nearest_robots(points, queries, 7, 4.5),
        )


@pytest.mark.parametrize("count, radius", [(7, 8.3), (7, 30.0), (2, 8.0), (25, 12.0)])
def test_a_search_that_stops_before_the_radius_finds_what_every_pair_finds(count, radius):
    """A radius several spacings wide (the separation rows' search: 8.3 m on a 2 m grid):
    the rings stop once the nearest are known, with the lattice's exact ties at the ring
    where they stop, a jittered lattice and a lattice with a hole and a far robot."""
    rng = np.random.default_rng(count)
    lattice = _lattice(900)
    holed = np.delete(lattice, np.arange(400, 480), axis=0)
    holed[0] = (500.0, 500.0)
    for points in (lattice, lattice + rng.normal(0.0, 0.3, lattice.shape), holed):
        queries = np.arange(len(points))
        np.testing.assert_array_equal(
            nearest_robots(points, queries, count, radius),
            all_pairs.nearest_robots(points, queries, count, radius),
        )


def _check_pairs(points: np.ndarray, radii: np.ndarray) -> None:
    """The same neighbours and nearest distances; the pairs a subset of every pair's, in its
    order, holding every overlap and the same first smallest gap. (Distances to 1e-12 m:
    numpy's hypot and the kernel's libm may differ in the last bit on some CPUs; the ties
    are ``TIE_M`` wide, far beyond it.)"""
    nearest_d, nearest, a, b, gap = closest_pairs(points, radii, TIE_M)
    every_d, every, ea, eb, egap = all_pairs.closest_pairs(points, radii, TIE_M)
    np.testing.assert_allclose(nearest_d, every_d, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(nearest, every)
    pairs = list(zip(a.tolist(), b.tolist(), strict=True))
    index = {pair: m for m, pair in enumerate(zip(ea.tolist(), eb.tolist(), strict=True))}
    assert all(pair in index for pair in pairs)
    assert [index[pair] for pair in pairs] == sorted(index[pair] for pair in pairs)
    np.testing.assert_allclose(gap, egap[[index[pair] for pair in pairs]], rtol=0, atol=1e-12)
    overlaps = {pair for pair, g in zip(index, egap, strict=True) if g < 0.0}
    assert overlaps == {pair for pair, g in zip(pairs, gap, strict=True) if g < 0.0}
    if egap.size:
        m, e = all_pairs.first_least(gap, TIE_M), all_pairs.first_least(egap, TIE_M)
        assert pairs[m] == (ea[e], eb[e]) and gap[m] == pytest.approx(egap[e], abs=1e-12)


def test_fewer_than_two_finite_positions_have_no_pairs():
    for points in (np.zeros((0, 2)), np.zeros((1, 2)), np.array([[0.0, 0.0], [np.nan, 1.0]])):
        nearest_d, nearest, a, b, gap = closest_pairs(points, np.full(len(points), 0.1), TIE_M)
        assert np.all(np.isinf(nearest_d)) and np.all(nearest == -1)
        assert a.size == b.size == gap.size == 0


def test_a_tie_within_rounding_goes_to_the_lower_index():
    """Two neighbours at distances that differ by rounding only (1e-13 m): the lower index,
    whichever is nearer by the rounding."""
    for rounding in (-1e-13, 1e-13):
        points = np.array([[0.0, 0.0], [-0.6, 1.04], [-0.6, -1.04 - rounding], [50.0, 50.0]])
        _, nearest, _, _, _ = closest_pairs(points, np.full(4, 0.1), TIE_M)
        assert nearest[0] == 1
