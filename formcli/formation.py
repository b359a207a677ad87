"""Leader-follower geometry (paper §II.A, DESIGN.md §4).

A follower keeps distance ``L`` (m) and angle ``Psi`` (rad) to its leader, both measured in
the leader's body frame (x forward, y to the left), angles counter-clockwise:

``convention="lateral"`` (default)
    ``Psi`` from the leader's left lateral axis: offset ``L (-sin Psi, cos Psi)``. The paper's
    16.7 and 163.3 deg make a symmetric wedge, 0.6 m behind and 2.0 m to either side.
``convention="heading"``
    ``Psi`` from the leader's heading: offset ``L (cos Psi, sin Psi)``. The paper's angles then
    put the followers 2.0 m ahead and 2.0 m behind, 0.6 m to the left.

The follower's desired heading is its leader's heading.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .angles import wrap

Convention = Literal["lateral", "heading"]
_OFFSET_ANGLE = {"heading": 0.0, "lateral": np.pi / 2}


def desired_poses(
    leader: np.ndarray, distance: float, angle: float, convention: Convention
) -> np.ndarray:
    """Follower poses that keep the formation with leader poses ``leader`` (k, 3) -> (k, 3)."""
    leader = np.atleast_2d(leader)
    bearing = leader[:, 2] + angle + _OFFSET_ANGLE[convention]
    out = leader.copy()
    out[:, 0] += distance * np.cos(bearing)
    out[:, 1] += distance * np.sin(bearing)
    return out


def measure(
    leader: np.ndarray, follower: np.ndarray, convention: Convention
) -> tuple[float, float]:
    """Actual ``(distance m, angle rad)`` of pose ``follower`` (3,) relative to ``leader`` (3,)."""
    dx, dy = follower[0] - leader[0], follower[1] - leader[1]
    bearing = np.arctan2(dy, dx) - leader[2] - _OFFSET_ANGLE[convention]
    return float(np.hypot(dx, dy)), float(wrap(bearing))


def predict_leader(current: np.ndarray, previous: np.ndarray, dt: float, steps: int) -> np.ndarray:
    """Leader poses at the next ``steps`` samples, from its two last measured poses (3,) each.

    Positions only, as in the paper: the leader's speed and turn rate are estimated by finite
    differences of its measured poses over the last sample and held constant (a constant-twist
    extrapolation, integrated with the plant's own forward-Euler kinematics). Returns (steps, 3).
    """
    delta = current[:2] - previous[:2]
    heading = np.array([np.cos(previous[2]), np.sin(previous[2])])
    speed = float(delta @ heading) / dt
    turn_rate = float(wrap(current[2] - previous[2])) / dt
    j = np.arange(steps)
    headings = current[2] + dt * turn_rate * j  # heading during sample j
    out = np.empty((steps, 3))
    out[:, 0] = current[0] + dt * speed * np.cumsum(np.cos(headings))
    out[:, 1] = current[1] + dt * speed * np.cumsum(np.sin(headings))
    out[:, 2] = headings + dt * turn_rate
    return out


def follower_references(
    leader_now: np.ndarray,
    leader_previous: np.ndarray,
    dt: float,
    steps: int,
    distance: float,
    angle: float,
    convention: Convention,
) -> tuple[np.ndarray, np.ndarray]:
    """A follower's desired pose now (3,) and over the next ``steps`` samples (steps, 3).

    ``desired_poses`` of the leader's measured pose and of ``predict_leader``'s extrapolation,
    computed in one pass (this runs for every follower at every step).
    """
    delta = leader_now[:2] - leader_previous[:2]
    speed = (delta[0] * np.cos(leader_previous[2]) + delta[1] * np.sin(leader_previous[2])) / dt
    turn_rate = float(wrap(leader_now[2] - leader_previous[2])) / dt
    headings = leader_now[2] + dt * turn_rate * np.arange(steps + 1)  # [0]: now
    poses = np.empty((steps + 1, 3))
    poses[0] = leader_now
    poses[1:, 0] = leader_now[0] + dt * speed * np.cumsum(np.cos(headings[:-1]))
    poses[1:, 1] = leader_now[1] + dt * speed * np.cumsum(np.sin(headings[:-1]))
    poses[1:, 2] = headings[1:]
    bearing = poses[:, 2] + angle + _OFFSET_ANGLE[convention]
    poses[:, 0] += distance * np.cos(bearing)
    poses[:, 1] += distance * np.sin(bearing)
    return poses[0], poses[1:]
