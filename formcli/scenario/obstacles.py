"""Obstacles of a scenario (the top-level ``obstacles:`` list) and their geometry.

Each model is a scenario entry told apart by its ``type``: ``circle`` (``center``,
``radius``), ``polygon`` (convex, ``points`` counter-clockwise or clockwise), ``wall`` (a
segment ``points: [[x0, y0], [x1, y1]]`` with a ``thickness``: every point within half the
thickness of the segment, so its ends are rounded) and ``moving_circle`` (``center`` at t = 0,
``radius``, ``velocity`` in m/s, straight on forever). Units: metres, seconds.

Every shape is convex, so the distance from a point to it is a convex function of the point
outside it, and its linearisation ``d(p) >= d(p0) + n . (p - p0)`` (``n`` the unit normal of
:meth:`_Obstacle.distance_and_normal` at ``p0``) never claims a point clear that is not: the
MPC keeps each predicted body out of the half-plane behind that line (``mpc``). The
geometry is the safety verdict's (``formcli.safety``: ``circle_distance``,
``segment_distance``, ``convex_distance``), so the rows and the verdict measure alike.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import BaseModel, Field, PositiveFloat, field_validator

from formcli.scenario.trajectory import SCENARIO_CONFIG, Pair

if TYPE_CHECKING:
    import numpy as np


class _Obstacle(BaseModel):
    model_config = SCENARIO_CONFIG

    def distance_and_normal(
        self, points: np.ndarray, times: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        """Signed distance (m) from ``points`` (k, 2) at ``times`` (k,) (s) to the shape
        (negative inside), shape (k,), and the unit normal (k, 2) pointing away from it: the
        gradient of the distance there."""
        raise NotImplementedError

    def highest(
        self, normals: np.ndarray, times: np.ndarray
    ) -> np.ndarray:  # pragma: no cover - abstract
        """``max n . x`` over the points ``x`` of the shape (its support function), for each
        unit normal ``n`` of ``normals`` (k, 2) at ``times`` (k,) (s), shape (k,) (m): the
        line ``n . p = highest`` supports the shape, which lies on its side
        ``n . p <= highest``."""
        raise NotImplementedError

    def moves(self) -> bool:
        return False


class CircleObstacle(_Obstacle):
    """A fixed disc."""

    type: Literal["circle"] = Field(description="A fixed disc. Required.")
    center: Pair = Field(description="Centre [x, y] (m). Required.")
    radius: PositiveFloat = Field(description="Radius, > 0 (m). Required.")

    def distance_and_normal(self, points: np.ndarray, times: np.ndarray) -> tuple:
        import numpy as np

        from formcli.safety import circle_distance

        return circle_distance(points, np.asarray(self.center, dtype=float), self.radius)

    def highest(self, normals: np.ndarray, times: np.ndarray) -> np.ndarray:
        import numpy as np

        return normals @ np.asarray(self.center, dtype=float) + self.radius


class MovingCircle(_Obstacle):
    """A disc moving at constant velocity: centre ``center + velocity t``."""

    type: Literal["moving_circle"] = Field(
        description="A disc moving at constant velocity. Required."
    )
    center: Pair = Field(description="Centre [x, y] at t = 0 (m). Required.")
    radius: PositiveFloat = Field(description="Radius, > 0 (m). Required.")
    velocity: Pair = Field(description="Velocity [vx, vy] of the centre (m/s). Required.")

    def centers(self, times: np.ndarray) -> np.ndarray:
        """Centres (k, 2) at ``times`` (k,) (s)."""
        import numpy as np

        t = np.asarray(times, dtype=float)[:, None]
        return np.asarray(self.center, dtype=float) + t * np.asarray(self.velocity, dtype=float)

    def distance_and_normal(self, points: np.ndarray, times: np.ndarray) -> tuple:
        from formcli.safety import circle_distance

        return circle_distance(points, self.centers(times), self.radius)

    def highest(self, normals: np.ndarray, times: np.ndarray) -> np.ndarray:
        import numpy as np

        return np.einsum("kj,kj->k", normals, self.centers(times)) + self.radius

    def moves(self) -> bool:
        return self.velocity != (0.0, 0.0)


class Wall(_Obstacle):
    """A straight wall: every point within ``thickness / 2`` of the segment (rounded ends)."""

    type: Literal["wall"] = Field(description="A straight wall of a thickness. Required.")
    points: list[Pair] = Field(
        min_length=2,
        max_length=2,
        description="The wall's centre line [[x0, y0], [x1, y1]], two distinct points (m). "
        "Required.",
    )
    thickness: PositiveFloat = Field(
        0.1, description="Thickness, > 0; half of it on either side of the line (m)."
    )

    @field_validator("points")
    @classmethod
    def _distinct(cls, points: list[Pair]) -> list[Pair]:
        if tuple(points[0]) == tuple(points[1]):
            raise ValueError(
                f"the wall's two points must differ (both are [{points[0][0]:g}, "
                f"{points[0][1]:g}]); for a round obstacle use type: circle"
            )
        return points

    def distance_and_normal(self, points: np.ndarray, times: np.ndarray) -> tuple:
        import numpy as np

        from formcli.safety import segment_distance

        a, b = (np.asarray(p, dtype=float) for p in self.points)
        distance, normal = segment_distance(points, a, b)
        return distance - self.thickness / 2, normal

    def highest(self, normals: np.ndarray, times: np.ndarray) -> np.ndarray:
        import numpy as np

        ends = np.asarray(self.points, dtype=float)  # (2, 2)
        return np.max(normals @ ends.T, axis=1) + self.thickness / 2


class Polygon(_Obstacle):
    """A fixed convex polygon."""

    type: Literal["polygon"] = Field(description="A fixed convex polygon. Required.")
    points: list[Pair] = Field(
        min_length=3,
        description="Corners [[x, y], ...], at least 3, in order around the polygon "
        "(either direction); the polygon must be convex (m). Required.",
    )

    @field_validator("points")
    @classmethod
    def _convex(cls, points: list[Pair]) -> list[Pair]:
        import numpy as np

        pts = np.asarray(points, dtype=float)
        edges = np.roll(pts, -1, axis=0) - pts
        if np.any(np.hypot(edges[:, 0], edges[:, 1]) == 0):
            i = int(np.flatnonzero(np.hypot(edges[:, 0], edges[:, 1]) == 0)[0])
            raise ValueError(
                f"consecutive corners must differ: points {i} and {(i + 1) % len(pts)} are "
                "the same; remove one of them"
            )
        nxt = np.roll(edges, -1, axis=0)
        cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
        scale = np.hypot(edges[:, 0], edges[:, 1]) * np.hypot(nxt[:, 0], nxt[:, 1])
        turns = cross / scale
        if np.all(np.abs(turns) < 1e-12):
            raise ValueError("the corners lie on one line: the polygon has no area")
        sign = np.sign(turns[np.argmax(np.abs(turns))])
        bad = np.flatnonzero(turns * sign < -1e-12)
        heading = np.arctan2(edges[:, 1], edges[:, 0])
        winding = np.sum(np.angle(np.exp(1j * (np.roll(heading, -1) - heading))))
        if bad.size or abs(abs(winding) - 2 * np.pi) > 1e-6:
            corner = (int(bad[0]) + 1) % len(pts) if bad.size else 0
            raise ValueError(
                f"the polygon is not convex (it turns the other way at point {corner}, "
                f"[{pts[corner, 0]:g}, {pts[corner, 1]:g}], or crosses itself); split it "
                "into convex polygons, each its own obstacle"
            )
        return points

    def distance_and_normal(self, points: np.ndarray, times: np.ndarray) -> tuple:
        import numpy as np

        from formcli.safety import convex_distance

        return convex_distance(points, np.asarray(self.points, dtype=float))

    def highest(self, normals: np.ndarray, times: np.ndarray) -> np.ndarray:
        import numpy as np

        return np.max(normals @ np.asarray(self.points, dtype=float).T, axis=1)


Obstacle = Annotated[CircleObstacle | Polygon | Wall | MovingCircle, Field(discriminator="type")]
"""One entry of the scenario's ``obstacles`` list, chosen by ``type``."""
