"""Reference trajectories for the root leader: pose as a function of time.

Each model is also a scenario section (``leader_reference`` in the YAML), told apart by its
``type``. ``poses(t)`` takes times in seconds, shape (k,), and returns poses ``[x, y, psi]``
(m, m, rad), shape (k, 3), with ``psi`` the direction of travel, continuous in time.

The module also holds the strict types every model of a scenario file shares
(:data:`SCENARIO_CONFIG`, :data:`Pair`, :data:`Triple`, :data:`Quintuple`): the reference's
models are the first to need them, and ``models`` imports them from here. Pydantic's lax mode
would read ``mass: "2"`` as 2.0 kg, ``mpc.control_horizon: true`` as 1 and ``mass: true`` as
1.0: a scenario's numbers must be numbers and its booleans booleans. Strict mode does that (an
integer is still a valid float), but it also wants a tuple where YAML can only give a list:
the tuple fields are therefore :data:`Pair`, :data:`Triple` and :data:`Quintuple`, lax for the
container, strict for the numbers inside.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    Strict,
    ValidationInfo,
    field_validator,
)

# numpy is imported by the functions that compute, so that the models alone (`formcli
# schema`) load none of it.
if TYPE_CHECKING:
    import numpy as np

SCENARIO_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, strict=True)
"""Unknown keys, non-finite numbers and values of another type are errors."""

Pair = Annotated[tuple[float, float], Strict(False)]
"""Two numbers, written as a YAML list."""

Triple = Annotated[tuple[float, float, float], Strict(False)]
"""Three numbers, written as a YAML list."""

Quintuple = Annotated[tuple[float, float, float, float, float], Strict(False)]
"""Five numbers, written as a YAML list."""


class _Reference(BaseModel):
    model_config = SCENARIO_CONFIG

    def poses(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def pose_table(self, t: np.ndarray) -> np.ndarray | None:
        """Poses at times ``t`` (k,), (k, 3), such that every run of consecutive rows equals,
        bit for bit, ``poses`` of those times alone; None when no such table exists.

        The closed loop looks up its horizon windows in one table instead of calling
        ``poses`` at every step. The default holds for models whose poses are computed time
        by time.
        """
        return self.poses(t)


def _poses(x: np.ndarray, y: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    import numpy as np

    return np.column_stack([x, y, np.unwrap(np.arctan2(dy, dx))])


class StraightQuadratic(_Reference):
    """The paper's path: a straight section along x, then ``y = y0 + a (x - x1)^2``.

    The reference moves at ``speed_x`` m/s along x throughout, so its speed grows on the curve
    and its turn rate peaks at ``2 a speed_x`` rad/s where the curve starts.
    """

    type: Literal["straight_quadratic"] = Field(
        "straight_quadratic",
        description="The paper's path: straight along x, then y = y0 + a (x - x1)^2.",
    )
    start: Pair = Field(
        (0.0, 0.0), description="Position [x0, y0] at t = 0; heading along +x there (m)."
    )
    speed_x: PositiveFloat = Field(
        1.0, description="Speed along x throughout, > 0; the speed grows on the curve (m/s)."
    )
    curve_start_x: float = Field(5.0, description="x1, where the curve begins (m).")
    curvature: float = Field(
        0.00625,
        description="a of y = y0 + a (x - x1)^2; the turn rate peaks at 2 a speed_x (1/m).",
    )

    def poses(self, t: np.ndarray) -> np.ndarray:
        return _poses(*self._path(t))

    def pose_table(self, t: np.ndarray) -> np.ndarray | None:
        import numpy as np

        x, y, dx, dy = self._path(t)
        # np.unwrap (in ``_poses``) leaves a heading alone when it is within pi of the one
        # before; with no such step anywhere, the unwrap of any window changes nothing either.
        if np.any(np.abs(np.diff(np.arctan2(dy, dx))) >= np.pi):
            return None
        return _poses(x, y, dx, dy)

    def _path(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Positions ``x, y`` (m) and velocities ``dx, dy`` (m/s) at times ``t`` (s)."""
        import numpy as np

        t = np.asarray(t, dtype=float)
        x = self.start[0] + self.speed_x * t
        s = np.maximum(x - self.curve_start_x, 0.0)
        y = self.start[1] + self.curvature * s**2
        return x, y, np.full_like(x, self.speed_x), 2 * self.curvature * s * self.speed_x


class StraightLine(_Reference):
    """Constant speed along a fixed heading."""

    type: Literal["line"] = Field("line", description="A straight line at constant speed.")
    start: Pair = Field((0.0, 0.0), description="Position [x, y] at t = 0 (m).")
    heading_deg: float = Field(
        0.0, description="Direction, counter-clockwise from the world x axis (deg)."
    )
    speed: PositiveFloat = Field(1.0, description="Constant speed, > 0 (m/s).")

    def poses(self, t: np.ndarray) -> np.ndarray:
        import numpy as np

        t = np.asarray(t, dtype=float)
        psi = np.deg2rad(self.heading_deg)
        x = self.start[0] + self.speed * t * np.cos(psi)
        y = self.start[1] + self.speed * t * np.sin(psi)
        return np.column_stack([x, y, np.full_like(t, psi)])


class Circle(_Reference):
    """Constant speed around a circle; ``clockwise`` picks the direction."""

    type: Literal["circle"] = Field("circle", description="A circle at constant speed.")
    center: Pair = Field((0.0, 0.0), description="Centre [x, y] (m).")
    radius: PositiveFloat = Field(5.0, description="Radius, > 0 (m).")
    speed: PositiveFloat = Field(1.0, description="Constant speed along the circle, > 0 (m/s).")
    start_angle_deg: float = Field(
        -90.0,
        description="Where the path starts: polar angle of the start point seen from the "
        "centre, counter-clockwise from the world x axis; -90 is south of the centre (deg).",
    )
    clockwise: bool = Field(
        False,
        description="Direction of travel; the heading at the start is start_angle_deg + 90 "
        "deg counter-clockwise, - 90 clockwise.",
    )

    def poses(self, t: np.ndarray) -> np.ndarray:
        import numpy as np

        from formcli.records import wrap

        t = np.asarray(t, dtype=float)
        sign = -1.0 if self.clockwise else 1.0
        theta = np.deg2rad(self.start_angle_deg) + sign * self.speed * t / self.radius
        x = self.center[0] + self.radius * np.cos(theta)
        y = self.center[1] + self.radius * np.sin(theta)
        # Whole turns are removed by a constant of the circle, not of the batch, so the
        # heading at a given time is the same whichever times are asked for together.
        start = np.deg2rad(self.start_angle_deg) + sign * np.pi / 2
        psi = theta + sign * np.pi / 2 - (start - wrap(start))
        return np.column_stack([x, y, psi])


class Waypoints(_Reference):
    """Straight segments through ``points`` at constant ``speed``; it stops at the last one.

    ``turn_radius = 0`` (default): the heading is that of the current segment (it turns in a
    step at each corner). ``turn_radius > 0``: every corner is replaced by the circular arc
    of that radius tangent to both segments (the path no longer passes through the inner
    points), so that the heading turns at ``speed / turn_radius`` rad/s; a formation of
    width ``w`` needs ``turn_radius > w / 2`` or its inner robots must stop or reverse at the
    corners. Each segment must be long enough for the arcs at its two ends. The heading stays
    at the last segment's once the path is finished.
    """

    type: Literal["waypoints"] = Field(
        "waypoints",
        description="Straight segments through points; it stops and holds the last point.",
    )
    points: list[Pair] = Field(
        min_length=2,
        description="[[x, y], ...], at least 2, consecutive points distinct; the path starts "
        "at the first (m). Required.",
    )
    speed: PositiveFloat = Field(1.0, description="Constant speed along the segments, > 0 (m/s).")
    turn_radius: NonNegativeFloat = Field(
        0.0,
        description="Radius of the arc that replaces every corner, tangent to both segments; "
        "0 keeps sharp corners (m). A formation w wide needs more than w / 2.",
    )

    # Field validators, so that an error points at the field (its line in the file) and
    # shows that field's value, not the whole leader_reference mapping.
    @field_validator("points")
    @classmethod
    def _distinct(cls, points: list[Pair]) -> list[Pair]:
        import numpy as np

        pts = np.asarray(points, dtype=float)
        same = np.flatnonzero(np.linalg.norm(np.diff(pts, axis=0), axis=1) == 0)
        if same.size:
            i = int(same[0])
            raise ValueError(
                f"consecutive waypoints must differ: points {i} and {i + 1} are both "
                f"[{pts[i, 0]:g}, {pts[i, 1]:g}]; remove one of them"
            )
        return points

    @field_validator("turn_radius")
    @classmethod
    def _room_for_arcs(cls, radius: float, info: ValidationInfo) -> float:
        import numpy as np

        if radius <= 0 or "points" not in info.data:  # points already reported
            return radius
        pts = np.asarray(info.data["points"], dtype=float)
        _, cuts = _corners(pts, radius)
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        need = cuts[:-1] + cuts[1:]  # tangent lengths at both ends of each segment
        short = np.flatnonzero(need > lengths * (1 + 1e-12))
        if short.size:
            i = int(short[0])
            ends = [k for k in (i, i + 1) if cuts[k] > 0]
            two = len(ends) > 1
            corners = f"points {ends[0]} and {ends[1]}" if two else f"point {ends[0]}"
            arcs = "arcs" if two else "arc"
            at = "corners" if two else "corner"
            needs = "need" if two else "needs"
            # the tangent lengths grow in proportion to the radius
            with np.errstate(divide="ignore", invalid="ignore"):
                fits = radius * np.nanmin(np.where(need > 0, lengths / need, np.inf))
            raise ValueError(
                f"segment {i} (points {i} to {i + 1}) is {lengths[i]:g} m long, shorter than "
                f"the {need[i]:.3g} m that the {arcs} of turn_radius {radius:g} m at its {at} "
                f"({corners}) {needs}; use turn_radius <= {fits:.3g} m, or move the points "
                "apart"
            )
        return radius

    def poses(self, t: np.ndarray) -> np.ndarray:
        import numpy as np

        t = np.asarray(t, dtype=float)
        pts = np.asarray(self.points, dtype=float)
        if self.turn_radius > 0:
            return self._rounded(t, pts)
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        arc = np.concatenate([[0.0], np.cumsum(lengths)])
        s = np.clip(self.speed * t, 0.0, arc[-1])
        i = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(seg) - 1)
        frac = (s - arc[i]) / lengths[i]
        xy = pts[i] + frac[:, None] * seg[i]
        heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        return np.column_stack([xy, heading[i]])

    def _rounded(self, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Poses on the path of straight pieces and corner arcs (``turn_radius > 0``)."""
        import numpy as np

        radius = self.turn_radius
        turns, cuts = _corners(pts, radius)
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        # pieces: line of segment i (shortened by the arcs), then the arc of corner i + 1
        starts, lines = [], []
        s0 = 0.0
        for i in range(len(seg)):
            line = lengths[i] - cuts[i] - cuts[i + 1]
            begin = pts[i] + cuts[i] * seg[i] / lengths[i]
            starts.append(s0)
            lines.append((begin, heading[i], line, 0.0))
            s0 += line
            if i + 1 < len(seg):
                arc = radius * abs(turns[i + 1])
                starts.append(s0)
                end = begin + line * seg[i] / lengths[i]
                lines.append((end, heading[i], arc, np.sign(turns[i + 1]) / radius))
                s0 += arc
        s = np.clip(self.speed * t, 0.0, s0)
        piece = np.clip(np.searchsorted(np.array(starts), s, side="right") - 1, 0, len(lines) - 1)
        out = np.empty((t.size, 3))
        for j, (begin, psi0, _, kappa) in enumerate(lines):
            sel = piece == j
            if not np.any(sel):
                continue
            sigma = s[sel] - starts[j]
            if kappa == 0.0:
                out[sel, 0] = begin[0] + sigma * np.cos(psi0)
                out[sel, 1] = begin[1] + sigma * np.sin(psi0)
                out[sel, 2] = psi0
            else:
                psi = psi0 + kappa * sigma
                out[sel, 0] = begin[0] + (np.sin(psi) - np.sin(psi0)) / kappa
                out[sel, 1] = begin[1] - (np.cos(psi) - np.cos(psi0)) / kappa
                out[sel, 2] = psi
        return out


REAIM_HOLD_M = 0.3
"""Distance (m) from a re-aimed goal within which its heading is held (``Goal.reaimed``)."""


class Goal(_Reference):
    """Straight from ``start`` to ``point`` at constant ``speed``; it stops there and holds it.

    For a robot that is its own group (a root leader with ``robots[].reference``), ``start``
    is left out: it is the robot's initial position (``Scenario.reference_of``). The heading
    is that of the straight line (``heading_deg`` when the start is the point itself).
    """

    type: Literal["goal"] = Field(
        "goal", description="Drive straight to a point at constant speed and stop there."
    )
    point: Pair = Field(description="The goal [x, y] (m). Required.")
    speed: PositiveFloat = Field(1.0, description="Constant speed on the way, > 0 (m/s).")
    start: Pair | None = Field(
        None,
        description="Where the path starts at t = 0 (m); null: the robot's initial position "
        "(as leader_reference: [0, 0]).",
    )
    heading_deg: float = Field(
        0.0,
        description="Heading held when the start is the goal itself, counter-clockwise from "
        "the world x axis (deg).",
    )

    reaim: bool = Field(
        False,
        description="false: the path is a timetable from start (a late robot is asked to catch "
        "up); true: every control step it is drawn anew from where the robot is, straight to "
        "the point at speed, so a robot that gave way is not asked to sprint and one pushed "
        "aside drives back to the point (its heading held within REAIM_HOLD_M of it).",
    )

    def reaimed(
        self, position: np.ndarray, held: float | None, t: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """The poses ``t`` (s, (T,), from now) ahead of a robot at ``position`` (m, (2,))
        driving straight to the point at ``speed``, shape (T, 3), and their heading (rad).

        Within ``REAIM_HOLD_M`` of the point the heading is ``held`` (the last one from
        farther away, or the line's from the start when the robot started that near): the
        line's direction from a robot a few millimetres off the point is noise.
        """
        import numpy as np

        way = np.asarray(self.point, dtype=float) - position
        length = float(np.hypot(*way))
        if held is None or length > REAIM_HOLD_M:
            held = self.poses(np.zeros(1))[0, 2] if length == 0.0 else float(np.arctan2(*way[::-1]))
        s = np.minimum(self.speed * np.asarray(t, dtype=float), length)
        unit = way / length if length > 0.0 else np.zeros(2)
        xy = position + s[:, None] * unit
        return np.column_stack([xy, np.full(len(s), held)]), held

    def poses(self, t: np.ndarray) -> np.ndarray:
        import numpy as np

        t = np.asarray(t, dtype=float)
        start = np.zeros(2) if self.start is None else np.asarray(self.start, dtype=float)
        way = np.asarray(self.point, dtype=float) - start
        length = float(np.hypot(*way))
        if length == 0.0:
            psi = np.deg2rad(self.heading_deg)
            return np.column_stack([np.full((t.size, 2), start), np.full(t.size, psi)])
        s = np.clip(self.speed * t, 0.0, length)
        xy = start + (s / length)[:, None] * way
        return np.column_stack([xy, np.full(t.size, np.arctan2(way[1], way[0]))])

    def from_start(self, start: tuple[float, float]) -> Goal:
        """This goal with ``start`` (m) where it has none."""
        return self if self.start is not None else self.model_copy(update={"start": start})


def _corners(pts: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn angle (rad, counter-clockwise positive) at each point, and the tangent length
    ``radius tan(|turn| / 2)`` (m) its arc cuts from the segments on either side; both 0 at
    the end points. Shapes (P,)."""
    import numpy as np

    from formcli.records import wrap

    seg = np.diff(pts, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turns = np.zeros(len(pts))
    turns[1:-1] = wrap(np.diff(heading))
    return turns, radius * np.tan(np.abs(turns) / 2)


LeaderReference = Annotated[
    StraightQuadratic | StraightLine | Circle | Waypoints | Goal, Field(discriminator="type")
]


def peak_speed(reference: _Reference, duration: float, dt: float) -> tuple[float, float]:
    """The largest speed (m/s) of ``reference`` between consecutive samples ``dt`` (s) apart
    over ``[0, duration]`` (s), and the time (s) it starts at."""
    import numpy as np

    count = min(int(round(duration / dt)), 100_000)
    t = np.linspace(0.0, duration, count + 1)
    with np.errstate(all="ignore"):
        xy = reference.poses(t)[:, :2]
        speeds = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    if not speeds.size or not np.all(np.isfinite(speeds)):
        return 0.0, 0.0
    i = int(np.argmax(speeds))
    return float(speeds[i]), float(t[i])
