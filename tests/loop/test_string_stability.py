"""String stability of a column with the default controller (``information: plan``).

The benchmark's own columns (``benchmarks/bench_string_stability.py``): 1 and 10 followers,
each 1 m behind the robot ahead, behind an accelerating leader that turns onto a parabola.
The last robot's errors to the robot ahead after the first 2 s (peak speed deviation from it,
peak |distance error|) must be no larger at depth 10 than at depth 1.
"""

from __future__ import annotations

import pytest
from paths import load_script


@pytest.fixture(scope="module")
def bench():
    return load_script("benchmarks/bench_string_stability.py")


@pytest.mark.parametrize("key", ["peak_speed_deviation_ahead", "peak_distance_error"])
def test_plan_column_ten_deep_is_no_worse_than_one_deep(bench, key):
    one, ten = bench.peaks(1, "plan"), bench.peaks(10, "plan")
    assert ten[key] <= one[key], (one[key], ten[key])
    assert ten["peak_abs_omega"] <= 1.0


def test_positions_column_amplifies_down_the_chain(bench):
    """The paper's information, reported as it is: each link amplifies (the benchmark's
    other mode); if this ever stops failing to be string-stable, the docs are wrong."""
    one, five = bench.peaks(1, "positions"), bench.peaks(5, "positions")
    assert five["peak_distance_error"] > 10 * one["peak_distance_error"]
