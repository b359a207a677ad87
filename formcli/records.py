"""Plain records of one closed-loop run: what the loop produces and the log stores, the
tolerance its formation is judged by (:mod:`formcli.verdict` judges), and the angle helpers
they are written with.

Angles are radians, positions metres, speeds m/s and rad/s, torques N·m, times seconds. The
module imports nothing of formcli: every layer reads and writes these records.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formcli.lazy import MadeWhenRead


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (rad) to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def unwrap_near(angle: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Shift ``angle`` by whole turns so that each entry lies within pi of ``near``."""
    return near + wrap(angle - near)


@dataclass(frozen=True)
class Tolerance:
    """How close a follower must stay to its slot, and for how long.

    Attributes
    ----------
    distance_m : float
        Largest ``|distance - desired distance|`` to its leader (m).
    angle_deg : float
        Largest ``|angle - desired angle|`` (deg, wrapped to (-180, 180]).
    hold_s : float
        How long before the end of the run it must have settled (s).
    """

    distance_m: float = 0.01
    angle_deg: float = 0.5
    hold_s: float = 2.0


DEFAULT_RADIUS_M = 0.1
"""Body radius of a robot whose log does not give one (m): the default robot's wheels, of
radius 0.05 m, 0.05 m from its centre, fit in it."""

OBSTACLE_KINDS = ("circle", "polygon", "wall", "moving_circle")


@dataclass(frozen=True)
class Obstacle:
    """One obstacle of the scene (a top-level ``obstacles:`` entry), as the log holds it; its
    geometry is :func:`formcli.safety.signed_distance`.

    Attributes
    ----------
    kind : str
        ``"circle"``, ``"polygon"`` (convex), ``"wall"`` (a segment with a thickness) or
        ``"moving_circle"``.
    center : tuple of two floats
        Circle centre (m); a moving circle's at t = 0.
    radius : float
        Circle radius (m).
    points : tuple of (x, y)
        Polygon corners, or a wall's two ends (m).
    thickness : float
        Wall thickness (m), centred on the segment.
    velocity : tuple of two floats
        A moving circle's velocity (m/s).
    """

    kind: str
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    points: tuple[tuple[float, float], ...] = ()
    thickness: float = 0.0
    velocity: tuple[float, float] = (0.0, 0.0)

    def to_json(self) -> dict:
        """The obstacle as the log's ``formcli.run`` metadata holds it (JSON-able)."""
        data: dict[str, Any] = {"type": self.kind}
        if self.kind in ("circle", "moving_circle"):
            data["center"] = list(self.center)
            data["radius"] = self.radius
        if self.kind == "moving_circle":
            data["velocity"] = list(self.velocity)
        if self.kind in ("polygon", "wall"):
            data["points"] = [list(p) for p in self.points]
        if self.kind == "wall":
            data["thickness"] = self.thickness
        return data

    @classmethod
    def from_json(cls, data: dict) -> Obstacle:
        """The obstacle :meth:`to_json` wrote (``ValueError`` for an unknown type)."""
        kind = str(data["type"])
        if kind not in OBSTACLE_KINDS:
            raise ValueError(f"unknown obstacle type {kind!r}")
        return cls(
            kind=kind,
            center=_pair(data.get("center", (0.0, 0.0))),
            radius=float(data.get("radius", 0.0)),
            points=tuple(_pair(p) for p in data.get("points", ())),
            thickness=float(data.get("thickness", 0.0)),
            velocity=_pair(data.get("velocity", (0.0, 0.0))),
        )

    def center_at(self, time_s: np.ndarray | float) -> np.ndarray:
        """Centre (m) at ``time_s`` (s): shape ``time_s.shape + (2,)``; fixed but for a moving
        circle."""
        t = np.asarray(time_s, dtype=float)[..., None]
        return np.asarray(self.center) + t * np.asarray(self.velocity)

    def label(self, index: int) -> str:
        """How messages name it: ``obstacles[2] (circle)``."""
        return f"obstacles[{index}] ({self.kind.replace('_', ' ')})"


def _pair(value: Any) -> tuple[float, float]:
    x, y = value
    return (float(x), float(y))


@dataclass(frozen=True)
class RobotInfo:
    """Static description of one robot in the run."""

    name: str
    role: str  # "leader" or "follower"
    leader: str | None  # name of the robot it follows; None for the root leader
    mass: float  # kg
    wheel_radius: float  # m
    half_axle: float  # m
    inertia: float  # kg m^2
    radius: float = DEFAULT_RADIUS_M  # m, its body (a disc about its centre)
    speed_limits: tuple[float, float] | None = None  # m/s, [min, max]; None: not known
    turn_rate_limit: float | None = None  # rad/s, largest |omega|; None: not known


@dataclass(frozen=True)
class RunInfo:
    """What is known before the first step."""

    scenario_name: str
    scenario_text: str  # the scenario file as loaded (YAML text)
    scenario_path: str
    solver: str
    solver_options: dict
    dt: float  # s, sample time
    steps: int  # planned number of control steps
    robots: tuple[RobotInfo, ...]
    versions: dict  # package -> version string
    tolerance: Tolerance = Tolerance()  # the formation verdict's (formation.tolerance)
    obstacles: tuple[Obstacle, ...] = ()  # the scenario's obstacles, for the safety verdict
    log_layout: str = "per_robot"  # the log's topics: "per_robot" or "fleet" (one a step)
    # the validated model of ``scenario_text`` when the run made it (a ``Scenario``; None in
    # a log read back): the log's encoders use it instead of parsing the text again, which
    # took as long as reading the file at 10,000 robots; not part of the log
    scenario: Any = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class SolveRecord:
    """The solver's report for one robot's QP at one step."""

    status: str
    converged: bool
    iterations: int
    residual: float
    solve_time: float  # s, wall clock (not deterministic)
    policy: str = ""  # failure policy used at this step: "", "hold", "fallback:NAME", "abort"
    # slack of the QP's safety rows (formcli.model.avoidance), 0 when unused or absent: how far the
    # plan exceeds a speed limit (m/s), a turn-rate limit (rad/s), or comes closer than the
    # clearance to a neighbour or an obstacle (m) over the horizon
    speed_slack: float = 0.0
    turn_slack: float = 0.0
    robots_slack: float = 0.0
    obstacles_slack: float = 0.0

    @property
    def solver_failed(self) -> bool:
        """Whether the run's own solver did not solve this QP (``solver_failed``)."""
        return solver_failed(self.converged, self.policy)


def solver_failed(converged: bool, policy: str) -> bool:
    """Whether the run's solver did not solve a QP, under every failure policy alike.

    The record holds the answer the policy used: the solver's own (``""``, ``hold``,
    ``abort``, ``apply``: not converged when it failed) or, under ``fallback:NAME``, the
    fallback's converged answer, recorded in place of the solver's failed one. Both are the
    run's solver failing, so both count in ``not_converged``.
    """
    return not converged or policy.startswith("fallback:")


@dataclass(frozen=True)
class RobotStep:
    """One robot at one control step.

    ``state`` is the state at the start of the step, ``torque`` the input applied during it.
    Formation fields are NaN for the root leader.
    """

    name: str
    state: np.ndarray  # shape (5,): x, y, psi, u, omega
    torque: np.ndarray  # shape (2,): tau_r, tau_l
    reference: np.ndarray  # shape (3,): x, y, psi the robot tracks at this step
    distance: float  # m, actual distance to its leader
    desired_distance: float  # m
    angle: float  # rad, actual formation angle to its leader (same convention as desired)
    desired_angle: float  # rad
    solve: SolveRecord

    @property
    def distance_error(self) -> float:
        """Actual minus desired distance (m)."""
        return self.distance - self.desired_distance

    @property
    def angle_error(self) -> float:
        """Actual minus desired angle (rad), wrapped to (-pi, pi]."""
        return float(wrap(self.angle - self.desired_angle))


@dataclass(frozen=True, kw_only=True)
class MotionArrays:
    """The motion fields of R robots' ``RobotStep`` records at one step, as arrays: what the
    loop's fleet arrays (:class:`FleetArrays`) and the log's step columns
    (``log.encoders.columns.FleetColumns``) both hold.

    Attributes
    ----------
    state : (R, 5); torque : (R, 2); reference : (R, 3)
    distance, desired_distance, angle, desired_angle : (R,) m, m, rad, rad
    """

    state: np.ndarray
    torque: np.ndarray
    reference: np.ndarray
    distance: np.ndarray
    desired_distance: np.ndarray
    angle: np.ndarray
    desired_angle: np.ndarray


@dataclass(frozen=True, kw_only=True)
class SolveArrays:
    """The ``SolveRecord`` fields of R robots at one step, as arrays: what the loop's fleet
    arrays (:class:`FleetArrays`) and the log's step columns both hold.

    Attributes
    ----------
    residual, solve_time : (R,) float; speed_slack, turn_slack, robots_slack,
    obstacles_slack : (R,) float (m/s, rad/s, m, m)
    converged : (R,) bool; iterations : (R,) int
    status, policy : list of str
    """

    residual: np.ndarray
    solve_time: np.ndarray
    speed_slack: np.ndarray
    turn_slack: np.ndarray
    robots_slack: np.ndarray
    obstacles_slack: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    status: list[str]
    policy: list[str]


@dataclass(frozen=True, kw_only=True)
class FleetArrays(MotionArrays, SolveArrays):
    """The robots of one step as arrays (R robots, in the order of ``StepRecord.robots``):
    the fields of their ``RobotStep`` records, the same numbers, for readers that take the
    fleet at once (the verdict, the log) instead of one record per robot.

    Attributes
    ----------
    names : (R,) str
    and the arrays of :class:`MotionArrays` and :class:`SolveArrays`
    """

    names: tuple[str, ...]

    @classmethod
    def of(cls, robots: Sequence[RobotStep]) -> FleetArrays:
        """The arrays of the records ``robots`` (read once, robot by robot)."""
        count = len(robots)
        solves = [r.solve for r in robots]

        def rows(values: list, width: int) -> np.ndarray:
            if not values:
                return np.zeros((0, width))
            return np.concatenate(values).astype(float, copy=False).reshape(-1, width)

        def numbers(values: Iterator, dtype: type = float) -> np.ndarray:
            return np.fromiter(values, dtype, count)

        return cls(
            names=tuple(r.name for r in robots),
            state=rows([r.state for r in robots], 5),
            torque=rows([r.torque for r in robots], 2),
            reference=rows([r.reference for r in robots], 3),
            distance=numbers(r.distance for r in robots),
            desired_distance=numbers(r.desired_distance for r in robots),
            angle=numbers(r.angle for r in robots),
            desired_angle=numbers(r.desired_angle for r in robots),
            residual=numbers(s.residual for s in solves),
            solve_time=numbers(s.solve_time for s in solves),
            speed_slack=numbers(s.speed_slack for s in solves),
            turn_slack=numbers(s.turn_slack for s in solves),
            robots_slack=numbers(s.robots_slack for s in solves),
            obstacles_slack=numbers(s.obstacles_slack for s in solves),
            converged=numbers((s.converged for s in solves), bool),
            iterations=numbers((s.iterations for s in solves), np.int64),
            status=[str(s.status) for s in solves],
            policy=[str(s.policy or "") for s in solves],
        )

    def robot(self, i: int) -> RobotStep:
        """Robot ``i``'s record (its arrays rows of these, its numbers Python's)."""
        return RobotStep(
            name=self.names[i],
            state=self.state[i],
            torque=self.torque[i],
            reference=self.reference[i],
            distance=self.distance[i].item(),
            desired_distance=self.desired_distance[i].item(),
            angle=self.angle[i].item(),
            desired_angle=self.desired_angle[i].item(),
            solve=SolveRecord(
                status=self.status[i],
                converged=bool(self.converged[i]),
                iterations=int(self.iterations[i]),
                residual=self.residual[i].item(),
                solve_time=self.solve_time[i].item(),
                policy=self.policy[i],
                speed_slack=self.speed_slack[i].item(),
                turn_slack=self.turn_slack[i].item(),
                robots_slack=self.robots_slack[i].item(),
                obstacles_slack=self.obstacles_slack[i].item(),
            ),
        )


class RobotSteps(MadeWhenRead[RobotStep]):
    """The ``RobotStep`` records of a step's :class:`FleetArrays`, each made when first read:
    a fleet's step is read as arrays by the loop's own readers, so it makes no record a robot
    unless asked. Compares equal to the tuple of its records.
    """

    __slots__ = ("_fleet",)
    _slice = tuple

    def __init__(self, fleet: FleetArrays) -> None:
        self._fleet = fleet
        super().__init__(len(fleet.names))

    def _make(self, index: int) -> RobotStep:
        return self._fleet.robot(index)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Sequence) and not isinstance(other, str):
            return tuple(self) == tuple(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"RobotSteps({tuple(self)!r})"


@dataclass(frozen=True)
class StepRecord:
    """Every robot at one control step."""

    index: int  # step number k, from 0
    time: float  # s, k * dt
    robots: Sequence[RobotStep]  # a tuple, or the fast path's ``RobotSteps`` (as ``fleet``)
    events: tuple[str, ...] = ()  # formation changes at this step (``/events``)
    phase: int = 0  # the formation schedule's phase of the step (0: formation.followers)
    # at a step whose formation was taken (the start with ``assign: optimal``, every change):
    # per follower (robot, the slot it took as the scenario names it, the robot it follows)
    slots: tuple[tuple[str, str, str], ...] = ()
    # ``robots`` as arrays, when the loop concluded the whole fleet at once (its fast path);
    # None otherwise: read ``robots``
    fleet: FleetArrays | None = field(default=None, compare=False, repr=False)


@dataclass
class RunSummary:
    """How a run ended."""

    status: str  # "completed", "interrupted", "aborted"
    steps: int
    message: str = ""
    extra: dict = field(default_factory=dict)
