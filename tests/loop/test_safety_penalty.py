"""The safety slacks' penalty raised where a plan uses a slack (``safety.max_penalty``).

A follower whose slot sits 14 m to the side of its leader swings with every turn of that
leader: the rows holding its speed back carry multipliers far above the default penalty of
1e5, so with the penalty fixed (``max_penalty`` equal to it) the plan breaks the speed limits
it could keep. The case is one column of the 8 x 8 grid of ``examples/make_grid_formation.py``
with its followers 0.4 m off their slots. The same holds for a user's tuning: the multipliers
grow with ``mpc.Q``, and the swapping wedge of the safety gallery with Q 100 times its default
drove its wings into each other with the penalty fixed.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from paths import SCENARIOS

from formcli.loop.closed_loop import ClosedLoop
from formcli.scenario import Scenario, load_scenario

LEVER = {
    "name": "lever",
    "robots": [
        {"name": "leader", "initial_state": {"x": 0.0, "y": 0.0, "speed": 0.85}},
        {"name": "near", "initial_state": {"x": -1.9905427, "y": -6.6396290, "speed": 0.85}},
        {"name": "far", "initial_state": {"x": -16.1574441, "y": -7.0372015, "speed": 0.85}},
    ],
    "formation": {
        "convention": "lateral",  # the grid's: the paper's controller
        "information": "positions",
        "slot_heading": "leader",
        "approach": None,
        "followers": [
            {"name": "near", "leader": "leader", "distance": 7.28011, "angle_deg": 164.054604},
            {"name": "far", "leader": "near", "distance": 14.0, "angle_deg": 90.0},
        ],
    },
    "leader_reference": {"type": "line", "start": [0.0, 0.0], "heading_deg": 0.0, "speed": 1.0},
    "simulation": {"dt": 0.05, "duration": 4.0},
}

TOLERANCE = 0.005
"""The safety verdict's tolerance on a speed limit (m/s)."""


def _speeds(**safety) -> tuple[np.ndarray, dict]:
    data = copy.deepcopy(LEVER)
    data["safety"] = safety
    loop = ClosedLoop(Scenario.model_validate(data))
    records = list(loop.run())
    far = np.array([r.robots[2].state[3] for r in records])
    assert all(robot.solve.converged for r in records for robot in r.robots)
    return far, loop.summary()


@pytest.fixture(scope="module")
def fixed():
    return _speeds(max_penalty=1e5)


@pytest.fixture(scope="module")
def raised():
    return _speeds()


def test_a_fixed_penalty_below_the_multipliers_breaks_limits_the_robot_could_keep(fixed):
    speeds, summary = fixed
    assert speeds.min() < -0.8  # reverses 4x faster than its -0.2 m/s limit (-1.16 measured)
    assert np.count_nonzero((speeds < -0.2 - TOLERANCE) | (speeds > 2.0 + TOLERANCE)) > 20
    assert summary["safety_penalty"] == {"raised_robot_steps": 0, "max_used": 1e5}
    assert summary["safety_slack"]["speed"]["max"] > 0.5


def test_the_raised_penalty_keeps_every_limit_and_says_where_it_was_raised(raised):
    speeds, summary = raised
    assert speeds.min() >= -0.2 - TOLERANCE
    assert speeds.max() <= 2.0 + TOLERANCE
    assert summary["safety_penalty"]["raised_robot_steps"] > 0
    assert 1e5 < summary["safety_penalty"]["max_used"] <= 1e7  # the default range: 100 x 1e5


@pytest.mark.parametrize("max_penalty", [1e5, None], ids=["fixed", "raised"])
def test_a_hundred_times_the_tracking_weight_needs_the_raised_penalty(max_penalty):
    """swap-wedge.yaml with Q = 100 x [1000, 300, 250], its first 4 s (the wings cross at
    about 3 s). Measured: fixed, the wings came 0.20 m apart (bodies 0.2 m: they touched,
    COLLISION) and one reached 2.51 m/s; raised, 0.32 m and within the limits."""
    scenario, _ = load_scenario(SCENARIOS / "swap-wedge.yaml")
    data = scenario.model_dump()
    data["mpc"]["Q"] = [1e5, 3e4, 2.5e4]
    data["safety"]["max_penalty"] = max_penalty
    data["simulation"]["duration"] = 4.0
    records = list(ClosedLoop(Scenario.model_validate(data)).run())
    names = [robot.name for robot in records[0].robots]
    left, right = names.index("left"), names.index("right")
    gap = min(np.hypot(*(r.robots[left].state[:2] - r.robots[right].state[:2])) for r in records)
    fastest = max(robot.state[3] for r in records for robot in r.robots)
    if max_penalty is None:
        assert gap > 0.29 and fastest <= 2.0 + TOLERANCE  # 0.3 m planned apart (margin 0.1)
    else:
        assert gap < 0.25 and fastest > 2.3


def test_max_penalty_below_the_penalty_is_refused():
    data = copy.deepcopy(LEVER)
    data["safety"] = {"penalty": 1e5, "max_penalty": 1e4}
    with pytest.raises(ValueError, match="max_penalty .* is below penalty"):
        Scenario.model_validate(data)
