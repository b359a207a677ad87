"""Leader-follower geometry (paper §II.A, docs/DESIGN.md §4).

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

import numpy as np

from formcli.compiled import aot
from formcli.model import Convention
from formcli.model.rollout import njit
from formcli.records import wrap

_OFFSET_ANGLE = {"heading": 0.0, "lateral": np.pi / 2}
_PAIR = np.array([-1, 0], dtype=np.int64)  # step_measures' ``leaders`` of a leader and follower


def offset_angle(convention: Convention) -> float:
    """Angle (rad) from the leader's heading to the axis ``Psi`` is measured from."""
    return _OFFSET_ANGLE[convention]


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
    """Actual ``(distance m, angle rad)`` of pose ``follower`` (3,) relative to ``leader`` (3,).

    ``step_measures`` of the pair (the closed loop's own computation, on every CPU)."""
    states = np.zeros((2, 5))
    states[0, :3] = leader
    states[1, :3] = follower
    distance, angle = step_measures(states, _PAIR, _OFFSET_ANGLE[convention])[1]
    return float(distance), float(angle)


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


@njit(cache=True)
def step_references(
    states: np.ndarray,
    previous: np.ndarray,
    leaders: np.ndarray,
    distances: np.ndarray,
    angles: np.ndarray,
    offset: float,
    first: bool,
    dt: float,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Every follower's desired pose now and over the horizon at one step, written into
    ``out``: ``desired_poses`` of the leader's measured pose and of ``predict_leader``'s
    extrapolation, computed in one pass (``tests/loop/test_batched_step.py`` holds it to them).

    Parameters
    ----------
    states : ndarray, shape (R, 5)
        Every robot's measured state.
    previous : ndarray, shape (R, 3)
        Every robot's pose one sample before (ignored when ``first``).
    leaders : ndarray of int, shape (R,)
        Index of each robot's leader; negative for a root leader, whose rows of ``out`` are
        left as they are.
    distances, angles : ndarray, shape (R,)
        Formation geometry (m, rad).
    offset : float
        ``offset_angle`` of the convention (rad).
    first : bool
        Step 0: the leader's previous pose is that of a leader at the follower's own speed
        and turn rate (``closed_loop``).
    dt : float
        Sample time (s).
    out : ndarray, shape (R, N + 1, 3)
        Row 0 the desired pose now, rows 1..N over the horizon.
    """
    steps = out.shape[1] - 1
    # the leader's path over the horizon, kept for the next follower of the same leader
    # (followers of one leader are mostly consecutive: a grid's hundred share each path)
    path = np.empty((steps + 1, 3))
    last = -1  # the leader whose path ``path`` holds (never one at ``first``)
    for b in range(states.shape[0]):
        lead = leaders[b]
        if lead < 0:
            continue
        if lead != last:
            _leader_path(states, previous, lead, b, first, dt, path)
            last = -1 if first else lead  # (at ``first`` the path is the follower's own)
        poses = out[b]
        for j in range(steps + 1):
            bearing = path[j, 2] + angles[b] + offset
            poses[j, 0] = path[j, 0] + distances[b] * np.cos(bearing)
            poses[j, 1] = path[j, 1] + distances[b] * np.sin(bearing)
            poses[j, 2] = path[j, 2]


@njit(cache=True, inline="always")
def _leader_path(
    states: np.ndarray,
    previous: np.ndarray,
    lead: int,
    b: int,
    first: bool,
    dt: float,
    path: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``predict_leader``'s extrapolation of robot ``lead``'s pose now and over the horizon
    (its measured pose, then its speed and turn rate of the last sample held), written into
    ``path`` (N + 1, 3); at ``first`` from a leader at follower ``b``'s speed and turn rate
    (``step_references``)."""
    steps = path.shape[0] - 1
    now0, now1, now2 = states[lead, 0], states[lead, 1], states[lead, 2]
    if first:  # one sample before, for a leader at the follower's speed and turn rate
        before2 = now2 - dt * states[b, 4]
        before0 = now0 - dt * states[b, 3] * np.cos(before2)
        before1 = now1 - dt * states[b, 3] * np.sin(before2)
    else:
        before0, before1, before2 = previous[lead, 0], previous[lead, 1], previous[lead, 2]
    delta0, delta1 = now0 - before0, now1 - before1
    speed = (delta0 * np.cos(before2) + delta1 * np.sin(before2)) / dt
    turn = now2 - before2
    turn_rate = (np.pi - np.mod(np.pi - turn, 2 * np.pi)) / dt
    path[0, 0], path[0, 1], path[0, 2] = now0, now1, now2
    sum_cos = 0.0
    sum_sin = 0.0
    for j in range(steps):
        heading = now2 + dt * turn_rate * j  # heading during sample j
        if j:
            sum_cos += np.cos(heading)
            sum_sin += np.sin(heading)
        else:
            sum_cos, sum_sin = np.cos(heading), np.sin(heading)
        path[j + 1, 0] = now0 + dt * speed * sum_cos
        path[j + 1, 1] = now1 + dt * speed * sum_sin
        path[j + 1, 2] = now2 + dt * turn_rate * (j + 1)


@njit(cache=True)
def step_measures(
    states: np.ndarray, leaders: np.ndarray, offset: float
) -> np.ndarray:  # pragma: no cover - compiled
    """``measure`` of every robot against its leader, (R, 2): distance (m) and angle (rad);
    NaN for a root leader (negative ``leaders`` entry)."""
    out = np.full((states.shape[0], 2), np.nan)
    for b in range(states.shape[0]):
        lead = leaders[b]
        if lead < 0:
            continue
        dx, dy = states[b, 0] - states[lead, 0], states[b, 1] - states[lead, 1]
        bearing = np.arctan2(dy, dx) - states[lead, 2] - offset
        out[b, 0] = np.hypot(dx, dy)
        out[b, 1] = np.pi - np.mod(np.pi - bearing, 2 * np.pi)
    return out


# ------------------------------------------------------------ references of the new controller
# Each works on the references of F followers at once, shape (F, N + 1, 3): row 0 the pose to
# be at now, rows 1..N the poses to track at steps k+1..k+N (the closed loop's layout).


def plan_references(
    leader_now: np.ndarray,
    leader_plans: np.ndarray,
    distances: np.ndarray,
    angles: np.ndarray,
    convention: Convention,
) -> np.ndarray:
    """Slots of the leaders' own predicted poses (``formation.information: plan``).

    Parameters
    ----------
    leader_now : ndarray, shape (F, 3)
        Each follower's leader's measured pose.
    leader_plans : ndarray, shape (F, N, 3)
        The poses each leader's MPC of this step predicts at steps k+1..k+N (its solved plan).
    distances, angles : ndarray, shape (F,)
        Formation geometry (m, rad).

    Returns
    -------
    ndarray, shape (F, N + 1, 3)
        The slot now and over the horizon, with the leader's heading.
    """
    poses = np.concatenate([leader_now[:, None, :], leader_plans], axis=1)
    bearing = poses[:, :, 2] + (angles + _OFFSET_ANGLE[convention])[:, None]
    out = poses.copy()
    out[:, :, 0] += distances[:, None] * np.cos(bearing)
    out[:, :, 1] += distances[:, None] * np.sin(bearing)
    return out


#: A slot moving slower than this along its leader's heading (m/s) keeps the leader's heading.
MIN_TRAVEL_SPEED = 0.05


def travel_headings(references: np.ndarray, dt: float) -> np.ndarray:
    """References (F, N + 1, 3) whose headings are the slots' directions of travel.

    A slot beside or behind a turning leader does not move along the leader's heading (a slot
    2 m behind a leader on a 10 m circle moves 11 deg off it), and a robot that cannot move
    sideways can hold that slot only heading where it moves. Every row's heading gains the
    mean, over the horizon, of the angle between the leader's heading and the slot's step
    from row j-1 to j (a step moving forward slower than :data:`MIN_TRAVEL_SPEED` counts as
    0). The mean, not each step's angle: the angle follows the leader's turn rate, and
    passing every wiggle of it on to the follower's heading amplifies them down a chain
    (measured: a column of six turned at 0.55 rad/s with per-step angles, 0.07 with the
    mean). Returns a new array.
    """
    step = np.diff(references[:, :, :2], axis=1)  # (F, N, 2)
    base = references[:, 1:, 2]
    cos_b, sin_b = np.cos(base), np.sin(base)
    along = step[..., 0] * cos_b + step[..., 1] * sin_b
    across = -step[..., 0] * sin_b + step[..., 1] * cos_b
    offset = np.where(along > MIN_TRAVEL_SPEED * dt, np.arctan2(across, along), 0.0)
    out = references.copy()
    out[:, :, 2] += np.mean(offset, axis=1)[:, None]
    return out


def approach_references(
    references: np.ndarray,
    poses: np.ndarray,
    dt: float,
    time_constant: float,
    beyond: float,
    max_angle: float,
    min_speed_fraction: float = 0.0,
) -> np.ndarray:
    """References (F, N + 1, 3) that lead each follower to its slot instead of asking for it.

    In the frame of the slot now (along its heading, across to its left) the follower at
    ``poses`` (F, 3) is ``(a, c)`` off. The part of each beyond ``beyond`` m (toward zero,
    ``a' = sign(a) max(|a| - beyond, 0)``) is added back to the slots over the horizon,
    decaying as ``exp(-t / T)``; the heading gains the angle of that approach,
    ``atan2(dc/dt, v + da/dt)`` with ``v`` the slot's speed. ``T`` is ``time_constant`` (s),
    or longer where the approach angle would exceed ``max_angle`` (rad): the robot turns at
    about 1 rad/s^2 only, and a steep approach asks for a turn it cannot make. ``T`` also
    grows so that a follower ahead of its slot is asked to move along at no less than
    ``min_speed_fraction`` of the slot's speed (``v - a'/T >= f v``): giving a lead back
    faster would ask it to brake to a stop or reverse. The decay is
    memoryless, so recomputing it at the next step from where the follower then is asks for
    the same path. Within ``beyond`` of the slot the references are the slots. Returns a new
    array.
    """
    now = references[:, 0]
    d = poses[:, :2] - now[:, :2]
    cos0, sin0 = np.cos(now[:, 2]), np.sin(now[:, 2])
    along = cos0 * d[:, 0] + sin0 * d[:, 1]
    across = -sin0 * d[:, 0] + cos0 * d[:, 1]
    along = np.sign(along) * np.maximum(np.abs(along) - beyond, 0.0)
    across = np.sign(across) * np.maximum(np.abs(across) - beyond, 0.0)
    step = np.diff(references[:, :, :2], axis=1)
    speed = np.maximum(np.min(np.hypot(step[..., 0], step[..., 1]), axis=1) / dt, 0.2)  # (F,)
    tau = np.maximum(time_constant, np.abs(across) / (speed * np.tan(max_angle)))
    tau = np.maximum(tau, np.maximum(along, 0.0) / (speed * (1.0 - min_speed_fraction)))
    t = dt * np.arange(references.shape[1])[None, :]
    decay = np.exp(-t / tau[:, None])  # (F, N + 1)
    off_along, off_across = along[:, None] * decay, across[:, None] * decay
    heading = references[:, :, 2]
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    out = references.copy()
    out[:, :, 0] += cos_h * off_along - sin_h * off_across
    out[:, :, 1] += sin_h * off_along + cos_h * off_across
    rate_along, rate_across = -off_along / tau[:, None], -off_across / tau[:, None]
    out[:, :, 2] += np.arctan2(rate_across, np.maximum(speed[:, None] + rate_along, 0.2))
    return out


# ------------------------------------------------------------------ trail following (issue 21)


def trail_offsets(
    distances: np.ndarray, angles: np.ndarray, convention: Convention
) -> tuple[np.ndarray, np.ndarray]:
    """A slot's rigid offset in its leader's frame, ``(along, across)`` (m each, shape (F,)):
    the arc length (``-along``, behind) and the lateral offset (``across``, to the left) a
    ``trail`` follower keeps on its leader's path. On a straight path the trail slot is the
    rigid one."""
    bearing = angles + _OFFSET_ANGLE[convention]
    return distances * np.cos(bearing), distances * np.sin(bearing)


class PathHistory:
    """A bounded record of one leader's travelled path: its measured poses, oldest first.

    A pose is kept only when it moved at least :attr:`SPACING` m from the last one, and the
    oldest are dropped once the path behind the second oldest is ``keep_m`` long, so the
    record holds at most about ``keep_m / SPACING + 2`` poses whatever the run's length. At
    the start the leader is taken to have come straight along its initial heading (a column
    that starts in a line is then on its leader's path at once).

    Parameters
    ----------
    pose : ndarray, shape (3,)
        The leader's measured pose at the start (m, m, rad).
    keep_m : float
        Arc length of path kept behind the newest pose (m).
    """

    SPACING = 1e-3  # m

    def __init__(self, pose: np.ndarray, keep_m: float) -> None:
        self.keep_m = float(keep_m)
        self.restart(pose)

    def restart(self, pose: np.ndarray) -> None:
        """Forget the path: the leader at ``pose`` (3,) came straight along its heading."""
        back = np.array([pose[0], pose[1], pose[2]], dtype=float)
        back[:2] -= self.keep_m * np.array([np.cos(pose[2]), np.sin(pose[2])])
        self.poses = np.array([back, pose[:3]], dtype=float)

    def add(self, pose: np.ndarray) -> None:
        """Append measured pose ``pose`` (3,) and drop what lies beyond ``keep_m``."""
        last = self.poses[-1]
        if np.hypot(pose[0] - last[0], pose[1] - last[1]) < self.SPACING:
            return
        poses = np.vstack([self.poses, pose[None, :3]])
        steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        behind = np.cumsum(steps[::-1])[::-1]  # arc length from each pose to the newest
        # keep the newest pose whose path behind reaches keep_m, and everything after it
        start = int(np.flatnonzero(behind >= self.keep_m)[-1]) if behind[0] >= self.keep_m else 0
        self.poses = poses[start:]


def trail_references(
    history: np.ndarray, ahead: np.ndarray, along: float, across: float
) -> np.ndarray:
    """A ``trail`` follower's references (N + 1, 3) on its leader's path.

    The path is the leader's travelled poses ``history`` (H, 3), oldest first, continued by
    ``ahead`` (N + 1, 3): its pose now (row 0) and its predicted poses over the horizon. At
    row j the reference is the point of that path ``-along`` m of arc length behind where the
    leader is at row j (so a reference that runs past the history's end lies on the
    predicted part), moved ``across`` m to the left of the path, with the leader's
    (interpolated) heading there. Behind the history's start the path goes on straight
    along its first heading.
    """
    path = np.concatenate([history, ahead], axis=0)
    steps = np.hypot(*np.diff(path[:, :2], axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    heading = np.unwrap(path[:, 2])
    target = arc[len(history) :] + along  # (N + 1,)
    x = np.interp(target, arc, path[:, 0])
    y = np.interp(target, arc, path[:, 1])
    h = np.interp(target, arc, heading)
    before = target < 0.0  # behind the kept path: straight along its first heading
    if np.any(before):
        x[before] = path[0, 0] + target[before] * np.cos(heading[0])
        y[before] = path[0, 1] + target[before] * np.sin(heading[0])
        h[before] = heading[0]
    out = np.empty((len(target), 3))
    out[:, 0] = x - across * np.sin(h)
    out[:, 1] = y + across * np.cos(h)
    out[:, 2] = h
    return out


def slot_measures(leader: np.ndarray, slot: np.ndarray, offset: float) -> tuple[float, float]:
    """``(distance m, angle rad)`` of pose ``slot`` (3,) from pose ``leader`` (3,), as
    ``step_measures`` measures a follower: the desired geometry of a trail slot now."""
    dx, dy = slot[0] - leader[0], slot[1] - leader[1]
    bearing = np.arctan2(dy, dx) - leader[2] - offset
    return float(np.hypot(dx, dy)), float(np.pi - np.mod(np.pi - bearing, 2 * np.pi))


if aot.load() is not None:  # the kernels compiled at install (formcli.compiled.aot)
    aot.bind(globals(), __name__)
