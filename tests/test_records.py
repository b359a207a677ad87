"""The records' arrays: ``FleetArrays`` read from records and back, ``RobotSteps`` made from
them when read."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

from formcli.records import FleetArrays, RobotStep, RobotSteps, SolveRecord


def _records(count: int, seed: int) -> tuple[RobotStep, ...]:
    rng = np.random.default_rng(seed)
    return tuple(
        RobotStep(
            name=f"r{i}",
            state=rng.normal(size=5),
            torque=rng.normal(size=2),
            reference=rng.normal(size=3),
            distance=float(rng.normal()) if i else math.nan,
            desired_distance=float(rng.normal()) if i else math.nan,
            angle=float(rng.normal()),
            desired_angle=float(rng.normal()),
            solve=SolveRecord(
                status=("solved", "max_iter", "hold")[i % 3],
                converged=i % 3 == 0,
                iterations=int(rng.integers(0, 500)),
                residual=float(rng.uniform()),
                solve_time=float(rng.uniform()),
                policy=("", "", "hold")[i % 3],
                speed_slack=float(rng.uniform()) * (i % 2),
                obstacles_slack=0.5 * (i % 4 == 1),
            ),
        )
        for i in range(count)
    )


def _same(a: RobotStep, b: RobotStep) -> bool:
    """Every field of ``a`` and ``b`` the same number (NaN as NaN) and of the same type."""
    left, right = asdict(a), asdict(b)
    left.update(left.pop("solve")), right.update(right.pop("solve"))
    for key, value in left.items():
        other = right[key]
        if isinstance(value, np.ndarray):
            if not np.array_equal(value, other, equal_nan=True):
                return False
        elif type(value) is not type(other) or not (
            value == other or (isinstance(value, float) and math.isnan(value) and math.isnan(other))
        ):
            return False
    return True


def test_fleet_arrays_of_records_give_each_record_back() -> None:
    records = _records(7, seed=3)
    arrays = FleetArrays.of(records)
    assert arrays.names == tuple(r.name for r in records)
    assert arrays.state.shape == (7, 5) and arrays.iterations.dtype == np.int64
    for i, record in enumerate(records):
        assert _same(arrays.robot(i), record), i
    assert not _same(arrays.robot(1), records[2])  # (the comparison can fail)


def test_robot_steps_make_each_record_once_when_read_and_equal_the_tuple() -> None:
    records = _records(5, seed=8)
    steps = RobotSteps(FleetArrays.of(records))
    assert len(steps) == 5
    assert steps[2] is steps[2] and steps[-1] is steps[4]
    assert [r.name for r in steps] == [r.name for r in records]
    assert all(_same(a, b) for a, b in zip(steps, records, strict=True))
    assert isinstance(steps[1:3], tuple) and [r.name for r in steps[1:3]] == ["r1", "r2"]
    assert (*steps,) == tuple(steps)
    assert steps == tuple(steps) and tuple(steps) == steps
    assert steps != tuple(steps)[:4]
    with pytest.raises(IndexError):
        steps[5]
    with pytest.raises(TypeError):
        hash(steps)
