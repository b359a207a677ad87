"""The safety gallery of scenarios/: each run, with the defaults, is formed and safe.

Each scenario is run in full through ``formcli.run`` and judged from its log (``Run``): the
formation verdict reached, the safety verdict safe (no collision, no limit exceeded), every
QP solved, and, from the states, no two bodies closer than their radii plus
``SAFE_GAP`` (the defaults keep 0.1 m beyond them; measured 0.30-0.31 m between centres, 0.3
planned), no body closer to an obstacle than ``SAFE_GAP`` beyond its radius (measured 0.10),
and every speed and turn rate inside the robots' limits. The limits are active in these runs
(the speed sits at 2.0 or -0.2 m/s while a robot catches up or brakes), so they are checked
with ``LIMIT_SLACK``, far above the solver's tolerance and far below a violation worth the
name (the issue's runs without limits reached 5.6 m/s and -0.84 m/s).
"""

from __future__ import annotations

import numpy as np
import pytest
from shipped_runs import shipped_run, shipped_scenario

import formcli

SAFETY_GALLERY = ("swap-wedge", "crossing-wedges", "column-obstacles", "wedge-moving-obstacle")
SAFE_GAP = 0.05  # m beyond the bodies (issue 20's goal)
LIMIT_SLACK = 1e-3  # m/s or rad/s


def _closest_pair(run: formcli.Run, radii: dict[str, float]) -> float:
    """The smallest gap between two bodies over the run (m, beyond their radii)."""
    names = list(run.robots)
    xy = np.stack([run.robots[n].state[:, :2] for n in names], axis=1)  # (k, R, 2)
    r = np.array([radii[n] for n in names])
    gaps = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1) - (r[:, None] + r[None, :])
    gaps[:, np.arange(len(names)), np.arange(len(names))] = np.inf
    return float(gaps.min())


def _obstacle_clearance(run: formcli.Run, scenario, radii: dict[str, float]) -> float:
    """The smallest gap between a body and an obstacle over the run (m, beyond its radius)."""
    best = np.inf
    for name, robot in run.robots.items():
        times = robot.time
        for obstacle in scenario.obstacles:
            distance, _ = obstacle.distance_and_normal(robot.state[:, :2], times)
            best = min(best, float(np.min(distance)) - radii[name])
    return best


@pytest.mark.parametrize("name", SAFETY_GALLERY)
def test_safety_gallery_is_formed_and_safe(name):
    scenario = shipped_scenario(name)
    assert "mpc" not in scenario.model_fields_set and "safety" not in scenario.model_fields_set
    run = shipped_run(name)
    assert run.status == "completed", run.message
    assert run.verdict.reached, run.verdict.line()
    assert run.solver_stats.not_converged == 0
    assert run.safety.safe and run.safety.collisions == 0, run.safety.line()
    radii = {r.name: r.radius for r in scenario.robots}
    assert _closest_pair(run, radii) >= SAFE_GAP
    if scenario.obstacles:
        assert _obstacle_clearance(run, scenario, radii) >= SAFE_GAP
    for robot in scenario.robots:
        state = run.robots[robot.name].state
        low, high = robot.speed_limits
        assert low - LIMIT_SLACK <= state[:, 3].min() and state[:, 3].max() <= high + LIMIT_SLACK
        assert np.abs(state[:, 4]).max() <= robot.turn_rate_limit + LIMIT_SLACK


def test_swapping_wedge_without_avoidance_collides():
    """``safety.avoid_robots: false`` is the controller before the safety rows: the wings of
    the swapping wedge drive through each other (0.008 m apart, measured)."""
    scenario = shipped_scenario("swap-wedge")
    data = scenario.file_data()
    data["safety"]["avoid_robots"] = False
    run = formcli.run(data)
    radii = {r.name: r.radius for r in scenario.robots}
    assert _closest_pair(run, radii) < -0.1  # the bodies overlap by more than half
    assert not run.safety.safe and run.safety.collisions > 0
