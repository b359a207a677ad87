"""The safety rows of every robot's QP: speed and turn-rate limits, separation from the
neighbours and clearance from the obstacles, each soft with an exact L1 penalty.

Rows, all on the QP's variable ``v`` (the change of the increments) and linearised about the
robot's nominal prediction ``y0``/``rates0`` of the step (``rollout``):

speed and turn-rate limits
    At the end of every move block (steps ``s_1, ..., s_{Nu-1}`` and ``N``). Between moves the
    torques are held, so the speed and the turn rate change linearly (``u' = (tau_r + tau_l) /
    (m r)``, ``omega' = b (tau_r - tau_l) / (r I_z)``, independent of the state): limits at
    the block ends hold over the whole horizon, exactly, with ``Nu`` points instead of ``N``.
separation
    At the check steps (:func:`check_steps`: dense near, sparse far, up to ``lookahead_s``), for
    each of the nearest ``max_neighbours`` robots within ``neighbour_radius_m`` (found through
    a grid of cells, ``proximity.nearest_robots``, so a step costs about ``R``, not ``R^2``;
    a robot whose position is not finite is no one's neighbour), a half-plane
    with normal ``n = (p0(t) - q(t)) / |p0(t) - q(t)|`` between the robot's nominal position
    ``p0`` (``p = p0 + Phi_xy v``) and the neighbour's predicted one ``q``:

    - a neighbour solved earlier in the step (a leader: levels are solved in turn) passes its
      plan of this step, which will not change: the robot keeps the whole distance,
      ``n . (p(t) - q(t)) >= r_i + r_j + margin`` (the separating hyperplane of sequential
      convex programming);
    - a neighbour solved at the same time passes its last plan, shifted by one step and moved
      to where it is now, and re-plans too. Both keeping the whole distance from the other's
      old plan let the pair come closer than it in the same step (measured on the swapping
      wedge: 0.24 m against 0.25 m kept, both plans meeting their rows), so each keeps its side
      of the plane through the midpoint, buffered by its own radius and half the margin,
      ``n . (p(t) - m(t)) >= r_i + margin / 2`` with ``m = (p0 + q) / 2`` (buffered Voronoi
      cells along the horizon): two robots that both keep it stay ``r_i + r_j + margin``
      apart.
obstacles
    At the same check steps, for the ``max_obstacles`` obstacles nearest now::

        d(p0) + n . (p - p0) >= r_i + margin

    with ``d`` and ``n`` the distance and outward normal of the obstacle at ``p0`` (at the
    step's time, for a moving circle): every obstacle is convex, so this half-plane never
    lets the body into it.

Every group has one slack ``s >= 0`` (per QP), in its rows as ``row + s >= lower`` or
``row - s <= upper``, and costs ``penalty s + s^2``: ``s = 0`` whenever the rows can be met
and ``penalty`` exceeds their multipliers (the L1 penalty is exact), and the QP is always
feasible, so the network always has its equilibrium. A slack above ``SLACK_TOLERANCE`` is a
limit or a clearance the plan does not keep: counted and recorded (``SolveRecord``).

A row group with nothing to hold (no neighbour near, fewer obstacles than ``max_obstacles``)
keeps its rows as zero rows with infinite bounds, so every robot's QP has the same shape (the
SDN solves them stacked) and such a row's multiplier stays 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formcli.model.proximity import nearest_robots
from formcli.model.safety_rows import limit_and_separation_rows, neighbour_inputs

KINDS = ("speed", "turn", "robots", "obstacles")
"""The slack groups, in the order of their slack columns."""

SLACK_QUADRATIC = 1.0
"""Weight of ``s^2`` of every safety slack (keeps the QP strictly convex)."""

MAX_CHECK_POINTS = 8
"""Most steps of the horizon with separation and obstacle rows."""

MAX_OBSTACLES = 4
"""Most obstacles (the nearest) with rows in one robot's QP."""

FIRST_CHECK = 2
"""The step of the horizon ``check_steps`` spaces its points from (the look-ahead if
shorter)."""


def check_steps(lookahead: int, points: int = MAX_CHECK_POINTS) -> np.ndarray:
    """Steps ``1..lookahead`` that carry separation and obstacle rows: roughly geometric, so
    the steps the next QPs re-plan are dense and the far ones sparse; always
    ``min(FIRST_CHECK, lookahead)`` and ``lookahead``. Shape (P,), int."""
    first = min(FIRST_CHECK, lookahead)
    count = min(points, lookahead - first + 1)
    steps = np.unique(np.round(np.geomspace(first, lookahead, count)).astype(int))
    return steps


def limit_steps(starts: np.ndarray, horizon: int) -> np.ndarray:
    """Indices into the rates of a prediction (0: step k+1) of the ends of the move blocks:
    ``s_1 - 1, ..., s_{Nu-1} - 1, N - 1``. Shape (Nu,), int."""
    return np.array([*(int(s) - 1 for s in starts[1:]), horizon - 1], dtype=np.int64)


KEEP_RIGHT = 0.5
"""How far a normal that points against the direction of travel turns to the robot's right
(the tangent of the turn when head-on): see :func:`_keep_right`."""


def _keep_right(
    nx: np.ndarray, ny: np.ndarray, heading: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The unit normals ``(nx, ny)`` turned toward the robot's right by ``KEEP_RIGHT`` times
    how much they point against its direction of travel ``heading`` (..., 2), unit.

    A neighbour or an obstacle dead ahead gives a normal straight back: its half-plane only
    brakes the robot, which the reference then pulls on (with two robots meeting head-on,
    or eight swapping through one point, neither can pass). Turned to the right, the plane
    lets it pass with the other on its left, and two robots meeting head-on both turn right,
    so their planes stay parallel (the rule of the road; ORCA-style symmetry breaking). A
    normal across or along the travel is left alone. The turned plane still supports the
    obstacle (``highest``) or splits the pair, so it never admits a point inside.
    """
    hx, hy = heading[..., 0], heading[..., 1]
    against = np.clip(-(nx * hx + ny * hy), 0.0, 1.0)
    tx = nx + KEEP_RIGHT * against * hy  # right of the heading: (hy, -hx)
    ty = ny - KEEP_RIGHT * against * hx
    length = np.hypot(tx, ty)
    return tx / length, ty / length


SEPARATION_TURN_DEG = 20.0
"""How far every separation normal turns clockwise (deg): see :func:`_turn_right`."""


def _turn_right(nx: np.ndarray, ny: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unit normals ``(nx, ny)`` of the separation planes turned clockwise by
    ``SEPARATION_TURN_DEG``: the right-hand rule of the road between robots.

    Robots meeting head-on, or eight swapping through one point, have normals straight back
    along their paths: the planes only brake them, and a symmetric crowd stops at the centre
    (measured on the antipodal swap with :func:`_keep_right`'s turn alone: bodies 0.13-0.20 m
    apart, never all at their goals). Turned clockwise, every plane leaves each robot a way
    past the other on its left, and the crowd turns into a roundabout. One rotation for
    every pair keeps a pair's two planes parallel: robot j's normal is minus robot i's,
    turned the same way, so the buffered Voronoi split still keeps the pair
    ``r_i + r_j + margin`` apart along it, and so at least that far apart.
    """
    angle = np.radians(SEPARATION_TURN_DEG)
    c, s = np.cos(angle), np.sin(angle)
    return c * nx + s * ny, c * ny - s * nx


def _nearest(positions: np.ndarray, indices: np.ndarray, count: int, radius: float) -> np.ndarray:
    """The ``count`` robots nearest to each of ``indices`` within ``radius`` (m), the robot
    itself among them, nearest first (ties by index): shape (r, count), ``len(positions)``
    where fewer are that near (``proximity.nearest_robots``)."""
    return nearest_robots(
        np.ascontiguousarray(positions, dtype=float),
        np.ascontiguousarray(indices, dtype=np.int64),
        min(count, len(positions)),
        float(radius),
    )


_NO_FINAL = np.zeros(0, dtype=bool)
"""``neighbour_inputs``'s ``final`` when no robot of the step is solved yet."""


@dataclass(frozen=True)
class FleetSafety:
    """What the safety rows of a run need that does not change between steps.

    Attributes (R robots in control order)
    ----------
    radii : (R,) m; speed_limits : (R, 2) m/s; turn_limits : (R,) rad/s
    margin : m; penalty : L1 weight of every slack
    neighbours : most neighbours per robot, 0 without separation rows
    radius : neighbour search radius (m)
    obstacles : the scenario's obstacles that have rows (empty when avoid_obstacles is off)
    obstacle_rows : most obstacles per robot
    checks : (P,) steps 1..L with separation and obstacle rows
    limits : (Nu,) indices of the limit rows (``limit_steps``)
    dt : s
    """

    radii: np.ndarray
    speed_limits: np.ndarray
    turn_limits: np.ndarray
    margin: float
    penalty: float
    neighbours: int
    radius: float
    obstacles: tuple
    obstacle_rows: int
    checks: np.ndarray
    limits: np.ndarray
    dt: float

    @classmethod
    def make(cls, scenario, robots: list, horizon: int, starts: np.ndarray, dt: float):
        """The safety of ``scenario`` for ``robots`` (its Robot models in control order)."""
        safety = scenario.safety
        count = len(robots)
        obstacles = tuple(scenario.obstacles) if safety.avoid_obstacles else ()
        neighbours = min(safety.max_neighbours, count - 1) if safety.avoid_robots else 0
        return cls(
            radii=np.array([r.radius for r in robots], dtype=float),
            speed_limits=np.array([r.speed_limits for r in robots], dtype=float),
            turn_limits=np.array([r.turn_rate_limit for r in robots], dtype=float),
            margin=float(safety.margin_m),
            penalty=float(safety.penalty),
            neighbours=neighbours,
            radius=float(safety.neighbour_radius(robots)),
            obstacles=obstacles,
            obstacle_rows=min(MAX_OBSTACLES, len(obstacles)),
            checks=check_steps(safety.lookahead_steps(horizon, dt)),
            limits=limit_steps(starts, horizon),
            dt=dt,
        )

    @property
    def kinds(self) -> tuple[str, ...]:
        """The slack groups of these QPs, in column order."""
        kinds = ["speed", "turn"]
        if self.neighbours:
            kinds.append("robots")
        if self.obstacle_rows:
            kinds.append("obstacles")
        return tuple(kinds)

    def rows(self, horizon: int) -> int:
        """Rows per QP (without the slacks' ``s >= 0`` rows)."""
        P = len(self.checks)
        return 4 * len(self.limits) + P * (self.neighbours + self.obstacle_rows)

    def nearest(self, positions: np.ndarray) -> np.ndarray | None:
        """Every robot's nearest robots within the neighbour radius, itself among them (the
        search of :meth:`step`, for all R robots at once): (R, K + 1) indices, R where
        fewer are that near; None without separation rows."""
        if not self.neighbours or not len(positions):
            return None
        every = np.arange(len(positions))
        return _nearest(positions, every, self.neighbours + 1, self.radius)

    def step(
        self,
        k: int,
        positions: np.ndarray,
        predicted: np.ndarray,
        indices: np.ndarray,
        final: np.ndarray | None = None,
        near: np.ndarray | None = None,
    ) -> StepSafety:
        """The rows' inputs of robots ``indices`` at step ``k``.

        Parameters
        ----------
        positions : (R, 2) every robot's position now (m)
        predicted : (R, N, 2) every robot's predicted positions at steps k+1..k+N (m)
        indices : (r,) the robots whose QPs are built
        final : (R,) bool, optional
            Robots whose ``predicted`` is their plan of this step (solved earlier in it);
            default none.
        near : (R, K + 1) int, optional
            :meth:`nearest` of ``positions`` (every robot's, found once for all the levels
            of a step); default: found here for ``indices``.
        """
        count = len(indices)
        P = len(self.checks)
        indices = np.asarray(indices, dtype=np.int64)
        if self.neighbours and count:
            if near is None:
                near = _nearest(positions, indices, self.neighbours + 1, self.radius)
            else:
                near = near[indices]
            # each robot's first K neighbours in its nearest-first row, without itself, in
            # one compiled pass over the fleet (their positions, distances and sides)
            others, need, split = neighbour_inputs(
                np.ascontiguousarray(near, dtype=np.int64),
                indices,
                len(positions),
                self.neighbours,
                np.ascontiguousarray(predicted, dtype=float),
                self.checks - 1,
                self.radii,
                self.margin,
                _NO_FINAL if final is None else np.ascontiguousarray(final, dtype=bool),
            )
            others = others.reshape(count, self.neighbours, P, 2)
        else:
            others = np.zeros((count, self.neighbours, P, 2))
            need = np.full((count, self.neighbours), np.nan)
            split = np.ones((count, self.neighbours), dtype=bool)
        chosen = np.full((count, self.obstacle_rows), -1, dtype=np.int64)
        if self.obstacle_rows:
            now = np.full(count, k * self.dt)
            clear = np.array(
                [o.distance_and_normal(positions[indices], now)[0] for o in self.obstacles]
            ).T  # (r, O)
            order = np.argsort(clear, axis=1, kind="stable")[:, : self.obstacle_rows]
            near_enough = np.take_along_axis(clear, order, axis=1) <= self.radius
            chosen = np.where(near_enough, order, -1)
        return StepSafety(self, indices, k, others, need, split, chosen)


@dataclass(frozen=True)
class StepSafety:
    """The safety rows' inputs of some robots at one step (``FleetSafety.step``)."""

    fleet: FleetSafety
    indices: np.ndarray  # (r,) robots in control order
    k: int
    others: np.ndarray  # (r, K, P, 2) neighbours' predicted positions at the check steps
    need: np.ndarray  # (r, K) distance to keep from each (m), NaN for no neighbour
    split: np.ndarray  # (r, K) bool: keep the own side of the midpoint plane (re-plans too)
    obstacles: np.ndarray  # (r, M) obstacle indices, -1 for none

    def subset(self, rows: np.ndarray) -> StepSafety:
        """These inputs for the robots at positions ``rows`` of ``indices``."""
        return StepSafety(
            self.fleet,
            self.indices[rows],
            self.k,
            self.others[rows],
            self.need[rows],
            self.split[rows],
            self.obstacles[rows],
        )

    def blocks(
        self, y0: np.ndarray, Phi: np.ndarray, rates0: np.ndarray, Phi_rates: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """The soft rows of these robots' QPs, ``lo <= A v + S s <= hi``.

        Parameters
        ----------
        y0, Phi : (r, 3N), (r, 3N, n) nominal poses and their sensitivities
        rates0, Phi_rates : (r, 2N), (r, 2N, n) nominal speeds and turn rates, sensitivities

        Returns
        -------
        A : (r, q, n); S : (r, q, len(kinds)); lo, hi : (r, q)
        used : (r, len(kinds)) bool, whether some row of the robot has a coefficient (not 0)
            in that slack column
        finite : (r,) bool, whether the robot's rows pass ``QP``'s checks (finite
            coefficients, ``lo <= hi``), as the kernel found them; None when there are
            obstacle rows (not checked here)
        """
        fleet = self.fleet
        kinds = fleet.kinds
        count, _, n = Phi.shape
        column = {kind: i for i, kind in enumerate(kinds)}
        idx = self.indices
        angle = np.radians(SEPARATION_TURN_DEG)  # (_turn_right's rotation, in the kernel)
        K, P = fleet.neighbours, len(fleet.checks)
        # the speed and turn-rate limits and the separation rows, in one compiled pass
        A0, S0, lo0, hi0, used, finite = limit_and_separation_rows(
            np.ascontiguousarray(Phi),
            np.ascontiguousarray(y0),
            np.ascontiguousarray(Phi_rates),
            np.ascontiguousarray(rates0),
            fleet.limits,
            fleet.checks - 1,
            fleet.speed_limits[idx],
            fleet.turn_limits[idx],
            np.ascontiguousarray(self.others).reshape(count, K * P, 2),
            np.ascontiguousarray(self.need, dtype=float),
            np.ascontiguousarray(self.split, dtype=bool),
            fleet.radii[idx] + fleet.margin / 2,
            float(np.cos(angle)),
            float(np.sin(angle)),
            np.array([column["speed"], column["turn"], column.get("robots", -1)]),
            len(kinds),
        )
        if not fleet.obstacle_rows:
            return A0, S0, lo0, hi0, used, finite
        A, S, lo, hi = [A0], [S0], [lo0], [hi0]
        checks = fleet.checks - 1
        px = Phi[:, 3 * checks]  # (r, P, n)
        py = Phi[:, 3 * checks + 1]
        own = np.stack([y0[:, 3 * checks], y0[:, 3 * checks + 1]], axis=-1)  # (r, P, 2)
        psi = y0[:, 3 * checks + 2]
        heading = np.stack([np.cos(psi), np.sin(psi)], axis=-1)  # (r, P, 2)
        M = fleet.obstacle_rows
        times = (self.k + fleet.checks) * fleet.dt
        distance = np.full((count, M, P), np.nan)
        normal = np.zeros((count, M, P, 2))
        for o, obstacle in enumerate(fleet.obstacles):
            robot, slot = np.nonzero(self.obstacles == o)
            if not robot.size:
                continue
            points = own[robot].reshape(-1, 2)
            at = np.tile(times, robot.size)
            _, nrm = obstacle.distance_and_normal(points, at)
            nx, ny = _keep_right(nrm[:, 0], nrm[:, 1], heading[robot].reshape(-1, 2))
            turned = np.column_stack([nx, ny])
            # the clearance along the turned normal: its supporting line of the obstacle
            d = np.einsum("kj,kj->k", turned, points) - obstacle.highest(turned, at)
            distance[robot, slot] = d.reshape(robot.size, P)
            normal[robot, slot] = turned.reshape(robot.size, P, 2)
        active = np.isfinite(distance)
        need = fleet.radii[idx][:, None, None] + fleet.margin
        rows = normal[..., :1] * px[:, None] + normal[..., 1:] * py[:, None]
        rows = np.where(active[..., None], rows, 0.0)
        lower = np.where(active, need - np.nan_to_num(distance), -np.inf)
        slack = np.zeros((count, M * P, len(kinds)))
        slack[:, :, column["obstacles"]] = np.where(active, 1.0, 0.0).reshape(count, M * P)
        A.append(rows.reshape(count, M * P, n))
        S.append(slack)
        lo.append(lower.reshape(count, M * P))
        hi.append(np.full((count, M * P), np.inf))
        # A row met by the nominal plan (v = 0) is kept hard: v = 0 meets every such row
        # and the torque rows together, so the QP stays feasible, and a robot never plans
        # into a violation it does not have. Only rows the nominal plan breaks get their
        # slack (the kernel's rows likewise).
        broken = lower.reshape(count, M * P) > 0
        S[-1] = S[-1] * broken[..., None]
        used[:, column["obstacles"]] = np.any(broken & active.reshape(count, M * P), axis=1)
        return (
            np.concatenate(A, axis=1),
            np.concatenate(S, axis=1),
            np.concatenate(lo, axis=1),
            np.concatenate(hi, axis=1),
            used,
            None,
        )
