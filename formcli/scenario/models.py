"""The Pydantic models of a scenario file, with the rules of each field.

Units: metres, seconds, kilograms, newton-metres; angles in degrees in the file (``*_deg``
fields), radians inside the program. Every model forbids unknown keys and non-finite numbers.

The ``mpc`` rules are field validators, not a check after the whole section: Pydantic skips
such a check when any field of the section fails, which would hide a problem behind another
(the ``simulation`` rule reads ``dt`` and ``duration`` only; the rules across sections,
``checks``, run on the raw data when the file is not valid).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    Discriminator,
    Field,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from formcli.errors import NAME_PATTERN
from formcli.model import Convention
from formcli.records import Tolerance
from formcli.scenario.checks import (
    DEFAULT_LOOKAHEAD_S,
    DEFAULT_MARGIN,
    DEFAULT_MAX_NEIGHBOURS,
    DEFAULT_MOVES,
    DEFAULT_PENALTY,
    DEFAULT_PENALTY_RANGE,
    DEFAULT_RADIUS,
    DEFAULT_SPEED_LIMITS,
    DEFAULT_TURN_RATE_LIMIT,
    PENALTY_STEP,
    POSE,
    TORQUES,
    Issue,
    _num,
    _raise,
    default_horizon,
    graph_issues,
    horizon_issues,
    horizon_warnings,
    obstacle_issues,
    problem_issues,
    reference_issues,
    root_reference_issues,
    run_length_issues,
    schedule_issues,
    torque_issues,
    trail_issues,
)
from formcli.scenario.limits import (
    MAX_DURATION,
    MAX_HORIZON,
    MAX_ROBOTS,
    MAX_SEED,
    MAX_SQP_ITERATIONS,
    MAX_STEPS,
    MIN_DT,
    R_RANGE,
    ROBOT_RANGES,
)
from formcli.scenario.obstacles import Obstacle
from formcli.scenario.trajectory import (
    SCENARIO_CONFIG,
    LeaderReference,
    Pair,
    Quintuple,
    StraightQuadratic,
    Triple,
)

# The model's code (numba kernels) and numpy are imported by the methods that make its
# objects or compute, so that the models alone (`formcli schema`) load neither.
if TYPE_CHECKING:
    import numpy as np

    from formcli.model.mpc import MPCSettings
    from formcli.model.robot import RobotParams


class _Model(BaseModel):
    model_config = SCENARIO_CONFIG


class InitialState(_Model):
    """Robot state at t = 0."""

    x: float = Field(0.0, description="Position x in the world frame at t = 0 (m).")
    y: float = Field(0.0, description="Position y in the world frame at t = 0 (m).")
    heading_deg: float = Field(
        0.0, description="Heading at t = 0, counter-clockwise from the world x axis (deg)."
    )
    speed: float = Field(0.0, description="Forward speed u at t = 0 (m/s).")
    omega: float = Field(0.0, description="Turn rate at t = 0, counter-clockwise (rad/s).")

    def vector(self) -> np.ndarray:
        """``[x, y, psi, u, omega]`` (5,), psi in rad."""
        import numpy as np

        return np.array([self.x, self.y, np.deg2rad(self.heading_deg), self.speed, self.omega])


def _bounded(name: str, unit: str) -> Any:
    """A float within ``ROBOT_RANGES[name]`` (both ends included), in ``unit``."""
    low, high = ROBOT_RANGES[name]

    def check(value: float) -> float:
        if value <= 0:
            raise ValueError("should be greater than 0")
        if not low <= value <= high:
            raise ValueError(
                f"must be {low:g} to {high:g} {unit}, the range of the robots this model is "
                "for (docs/SCENARIOS.md)"
            )
        return value

    return Annotated[
        float, AfterValidator(check), Field(json_schema_extra={"minimum": low, "maximum": high})
    ]


def _range(name: str, unit: str) -> str:
    low, high = ROBOT_RANGES[name]
    return f"{low:g} to {high:g} ({unit})"


Mass = _bounded("mass", "kg")
WheelRadius = _bounded("wheel_radius", "m")
HalfAxle = _bounded("half_axle", "m")
Inertia = _bounded("inertia", "kg·m²")


def _encodable(value: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise ValueError(
            f"holds a lone surrogate ({value[exc.start]!a} at character {exc.start}), which "
            "is not text: a log stores names as UTF-8"
        ) from None
    return value


Text = Annotated[str, AfterValidator(_encodable)]
"""A string that is text (UTF-8 can encode it: no lone surrogate)."""
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
Horizon = Annotated[PositiveInt, Field(le=MAX_HORIZON)]
"""A horizon (N or Nu) in steps."""


class Plant(_Model):
    """Model mismatch: the constants of the simulated robot where they differ from the
    robot's nominal ones, which its controller keeps (``null``: the nominal value)."""

    mass: Mass | None = Field(None, description=f"Simulated mass, {_range('mass', 'kg')}.")
    wheel_radius: WheelRadius | None = Field(
        None, description=f"Simulated wheel radius, {_range('wheel_radius', 'm')}."
    )
    half_axle: HalfAxle | None = Field(
        None, description=f"Simulated half axle, {_range('half_axle', 'm')}."
    )
    inertia: Inertia | None = Field(
        None, description=f"Simulated moment of inertia, {_range('inertia', 'kg·m²')}."
    )


class Robot(_Model):
    """One differential-drive robot (defaults: the paper's robot)."""

    name: str = Field(
        min_length=1,
        pattern=NAME_PATTERN,
        description="Unique robot name (letters, digits, _ . -), used in topics and in "
        "formation. Required.",
    )
    mass: Mass = Field(2.0, description=f"Mass m, {_range('mass', 'kg')}.")
    wheel_radius: WheelRadius = Field(
        0.05, description=f"Wheel radius r, {_range('wheel_radius', 'm')}."
    )
    half_axle: HalfAxle = Field(
        0.05, description=f"Half the distance between the wheels b, {_range('half_axle', 'm')}."
    )
    inertia: Inertia = Field(
        1.0,
        description="Moment of inertia I_z about the centre of mass, "
        f"{_range('inertia', 'kg·m²')}.",
    )
    initial_state: InitialState = Field(
        InitialState(),
        description="State at t = 0; need not lie on the leader's path or in the follower's "
        "slot (an offset is a transient the MPC closes).",
    )
    initial_torque: Pair = Field(
        (0.0, 0.0),
        description="Torques [right, left] applied before t = 0, the MPC's u(k-1) at the "
        "first step; inside mpc.torque_limits (N·m).",
    )
    plant: Plant = Field(
        Plant(),
        description="Model mismatch: the simulated robot's constants where they differ from "
        "the nominal ones above, which the controller keeps (null: the nominal value).",
    )
    radius: PositiveFloat = Field(
        DEFAULT_RADIUS,
        description="Radius of the robot's body, a disc about its centre, > 0 (m); the "
        "default fits the default robot (wheels of radius 0.05 m, 0.05 m from the centre).",
    )
    speed_limits: Pair = Field(
        DEFAULT_SPEED_LIMITS,
        description="Forward speed limits [min, max], min <= 0 < max; the MPC keeps its "
        "predicted speeds inside them (soft: safety.penalty) (m/s).",
    )
    turn_rate_limit: PositiveFloat = Field(
        DEFAULT_TURN_RATE_LIMIT,
        description="Largest |turn rate|, > 0; the MPC keeps its predicted turn rates inside "
        "[-limit, limit] (soft: safety.penalty) (rad/s).",
    )
    reference: LeaderReference | None = Field(
        None,
        description="A root leader's own reference, chosen by type like leader_reference "
        "(a goal's start is the robot's initial position); null: leader_reference. Only for "
        "robots that follow nobody.",
    )

    @field_validator("speed_limits")
    @classmethod
    def _check_speed_limits(cls, value: tuple[float, float]) -> tuple[float, float]:
        low, high = value
        issues: list[Issue] = []
        if low > 0:
            message = f"must be <= 0: the robot must be able to stop (found {_num(low)})"
            issues.append(((0,), message))
        if high <= 0:
            message = f"must be > 0: the robot must be able to drive forward (found {_num(high)})"
            issues.append(((1,), message))
        _raise("Robot", issues)
        return value

    def params(self) -> RobotParams:
        """The nominal constants: the controller's model."""
        from formcli.model.robot import RobotParams

        return RobotParams(self.mass, self.wheel_radius, self.half_axle, self.inertia)

    def plant_params(self) -> RobotParams:
        """The simulated robot's constants (``plant``, else the nominal ones)."""
        from formcli.model.robot import RobotParams

        p = self.plant
        return RobotParams(
            self.mass if p.mass is None else p.mass,
            self.wheel_radius if p.wheel_radius is None else p.wheel_radius,
            self.half_axle if p.half_axle is None else p.half_axle,
            self.inertia if p.inertia is None else p.inertia,
        )


class FollowerMode(_Model):
    """How a follower's slot is placed (issue 21): its own class, so that the fields of
    formation changes stay apart from the others in merges."""

    mode: Literal["rigid", "trail"] = Field(
        "rigid",
        description="'rigid': the slot is the point at distance and angle_deg fixed in the "
        "leader's frame (it swings outward behind a turning leader); 'trail': the slot's "
        "offset in the leader's frame, (along, across), is laid along the leader's travelled "
        "path: the point -along m of arc length behind the leader on its path, across m to "
        "the left of the path there, with the leader's heading there (a column: angle_deg "
        "straight behind, the point distance m back along the path). A trail slot must not "
        "be ahead of its leader.",
    )


class Follower(FollowerMode):
    """A follower keeps ``distance`` and ``angle_deg`` to its ``leader``."""

    name: str = Field(description="The follower: one of the robots, listed once. Required.")
    leader: str = Field(
        description="The robot it follows: the root leader or another follower. Required."
    )
    distance: PositiveFloat = Field(
        description="Desired distance L_d to its leader, > 0 (m). Required."
    )
    angle_deg: float = Field(
        description="Desired angle Psi_d to its leader, counter-clockwise from the axis that "
        "formation.convention names (deg). Required."
    )


class FormationTolerance(_Model):
    """When a follower counts as in its slot, for the run's verdict (``formcli.verdict``)."""

    distance_m: PositiveFloat = Field(
        0.01, description="Largest |distance error| to its leader that counts as in slot (m)."
    )
    angle_deg: PositiveFloat = Field(
        0.5, description="Largest |angle error| to its leader that counts as in slot (deg)."
    )
    hold_s: NonNegativeFloat = Field(
        2.0,
        description="How long before the end of the run a follower must have settled for "
        "the formation to count as reached (s).",
    )

    def to_tolerance(self) -> Tolerance:
        return Tolerance(self.distance_m, self.angle_deg, self.hold_s)


class Approach(_Model):
    """An approach reference that leads a follower far from its slot toward it: the part of
    its along- and cross-track offset beyond ``beyond_m`` decays as
    ``exp(-t / time_constant_s)`` over the horizon, the approach angle at most
    ``max_angle_deg`` and, for a follower ahead of its slot, its speed along at least
    ``min_speed_fraction`` of the slot's."""

    # (computed by formation.approach_references)

    time_constant_s: PositiveFloat = Field(
        1.0, description="Time constant of the approach's decay, > 0 (s)."
    )
    beyond_m: NonNegativeFloat = Field(
        0.05,
        description="Offsets (along, across) up to this are tracked as they are; only the "
        "part beyond it is approached (m).",
    )
    max_angle_deg: float = Field(
        30.0,
        gt=0.0,
        lt=90.0,
        description="Largest angle of the approach to the slot's heading (deg); the decay "
        "slows down to keep it.",
    )
    min_speed_fraction: float = Field(
        0.5,
        ge=0.0,
        lt=1.0,
        description="A follower ahead of its slot is led back at no less than this fraction "
        "of the slot's speed, 0 <= f < 1 (1: dimensionless); the decay slows down to keep it.",
    )


class ScheduleAt(_Model):
    """When a formation change happens: exactly one of its fields."""

    time_s: NonNegativeFloat | None = Field(None, description="At this time of the run (s).")
    waypoint: NonNegativeInt | None = Field(
        None,
        description="When the root leader's waypoints reference reaches points[waypoint] (0: "
        "the first point), at its length along the sharp-cornered path over its speed.",
    )
    distance_m: NonNegativeFloat | None = Field(
        None,
        description="Once the first root leader has travelled this far, measured along its "
        "positions (m).",
    )

    @model_validator(mode="after")
    def _one(self) -> ScheduleAt:
        given = [k for k in ("time_s", "waypoint", "distance_m") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "give exactly one of time_s, waypoint or distance_m"
                + (f" (given: {', '.join(given)})" if given else "")
            )
        return self


class ScheduleEntry(_Model):
    """A formation change: from ``at`` on, ``followers`` is the formation."""

    at: ScheduleAt = Field(description="When: {time_s}, {waypoint} or {distance_m}. Required.")
    followers: list[Follower] = Field(
        description="The whole formation from then on, as formation.followers (every robot "
        "but the root leaders listed once). Required.",
    )


class FormationChanges(_Model):
    """Formations that change during a run and who takes which slot (issue 21): the fields
    of their own class, so that merges keep them apart from the others."""

    schedule: list[ScheduleEntry] = Field(
        [],
        description="Formation changes in the order they happen, each {at, followers}; before "
        "the first, formation.followers holds.",
    )
    assign: Literal["fixed", "optimal"] = Field(
        "fixed",
        description="Who takes which slot: 'fixed', the names given; 'optimal', at the start "
        "and at every change the followers take the slots of least total squared distance "
        "(every follower named in a slot, and every leader that is a follower, is a slot).",
    )


class Formation(FormationChanges):
    """Who follows whom, at which distance and angle, and what each follower knows."""

    convention: Convention = Field(
        "lateral",
        description="Axis the followers' angle_deg is measured from, in the leader's frame: "
        "'lateral' from its left axis (the paper's 16.7 and 163.3 deg are a symmetric wedge), "
        "'heading' from its heading.",
    )
    followers: list[Follower] = Field(
        [],
        description="One entry per follower; every robot but the root leader is listed.",
    )
    tolerance: FormationTolerance = Field(
        FormationTolerance(),
        description="When a follower counts as in its slot, for the run's formation verdict.",
    )
    information: Literal["plan", "positions"] = Field(
        "plan",
        description="What a follower knows of its leader: 'plan', the poses the leader's MPC "
        "of the same step predicts (leaders are solved first; string-stable chains); "
        "'positions', its two last measured poses, extrapolated (the paper's).",
    )
    approach: Approach | None = Field(
        Approach(),
        description="A reference that leads a follower far from its slot toward it; null: "
        "followers track their slots as they are.",
    )
    slot_heading: Literal["travel", "leader"] = Field(
        "travel",
        description="Heading of a slot: 'travel', its direction of travel (the leader's "
        "heading plus the mean angle of the slot's motion over the horizon); 'leader', the "
        "leader's heading (the paper's).",
    )


class Limits(_Model):
    """Lower and upper limits; ``null`` leaves that side unbounded."""

    min: list[float | None] = Field(
        description="Lower limits, one per input or output, null for none (unit of the "
        "limited quantity). Required."
    )
    max: list[float | None] = Field(
        description="Upper limits, one per input or output, null for none (unit of the "
        "limited quantity). Required."
    )

    def arrays(self, size: int, label: str) -> tuple[np.ndarray, np.ndarray]:
        import numpy as np

        if len(self.min) != size or len(self.max) != size:
            raise ValueError(f"{label} needs {size} values in min and in max")
        lo = np.array([-np.inf if v is None else v for v in self.min], dtype=float)
        hi = np.array([np.inf if v is None else v for v in self.max], dtype=float)
        return lo, hi

    def issues(self, label: str, names: Sequence[str]) -> list[Issue]:
        """Problems of these limits for values ``names`` (one per input or output)."""
        size = len(names)
        found = []
        for side in ("min", "max"):
            values = getattr(self, side)
            if len(values) != size:
                found.append(
                    (
                        (label, side),
                        f"needs {size} values ({', '.join(names)}), null for no limit "
                        f"(found {len(values)})",
                    )
                )
        if found:
            return found
        for i, (lo, hi) in enumerate(zip(self.min, self.max, strict=True)):
            if lo is not None and hi is not None and not lo < hi:
                found.append(
                    (
                        (label, "min", i),
                        f"must be below {label}.max.{i} = {_num(hi)} ({names[i]}; found "
                        f"{_num(lo)})",
                    )
                )
        return found


def _below(issues: list[Issue]) -> list[Issue]:
    """``issues`` located below their field: the field's name (the first part) dropped."""
    return [(loc[1:], message) for loc, message in issues]


def _unbounded(size: int) -> Limits:
    return Limits(min=[None] * size, max=[None] * size)


class SoftOutputLimits(_Model):
    """Output limits as soft constraints: slack ``s >= 0`` per output, over the horizon.

    The rows become ``y_min - s <= y <= y_max + s`` and the cost gains
    ``penalty * ||s||^2 + linear_penalty * sum(s)`` (units of the cost per m² or rad²,
    compare with Q).
    """

    penalty: PositiveFloat = Field(
        description="Weight rho of the squared slack, > 0; compare with Q (cost per m² or "
        "rad²). Required."
    )
    linear_penalty: NonNegativeFloat = Field(
        0.0,
        description="Weight of the slack itself, >= 0; large enough, a limit that can be met "
        "is met exactly (cost per m or rad).",
    )


class MPC(_Model):
    """MPC settings shared by every robot."""

    horizon: Horizon | None = Field(
        None,
        description=f"Prediction horizon N, 1 to {MAX_HORIZON:,} (steps), at any dt; null: 3 "
        "s of steps of simulation.dt, round(3 / dt) (60 at dt = 0.05 s), what this robot "
        "needs to turn toward a slot 0.8 m aside and back (docs/FORMATIONS.md).",
    )
    control_horizon: Horizon | None = Field(
        None,
        description="Nu, 1 <= Nu <= N: torque increments (moves) chosen, the torques held "
        "between and after them; null: 6, or N if shorter.",
    )
    move_blocking: Literal["spread", "none"] = Field(
        "spread",
        description="Steps the Nu moves take effect at: 'spread' over the first half of the "
        "horizon with doubling gaps, at least one step apart (N = 60, Nu = 6: 0, 1, 3, 7, 15, "
        "30; N = 15: 0, 1, 2, 3, 4, 8): fractions of N, so they follow the default horizon's "
        "dt; 'none', steps 0..Nu-1 (the paper's).",
    )
    error_frame: Literal["slot", "world"] = Field(
        "slot",
        description="Frame of the pose errors Q weighs: 'slot', along-track, cross-track and "
        "heading in the frame of each reference pose; 'world', x, y and heading (the paper's).",
    )
    Q: Triple = Field(
        (1000.0, 300.0, 250.0),
        description="Diagonal weight of the pose errors in error_frame ([along, cross, psi] "
        "or [x, y, psi]), each >= 0, not all 0 (1/m², 1/m², 1/rad²).",
    )
    speed_weights: Pair = Field(
        (30.0, 10.0),
        description="Weights of the speed and turn-rate errors at every step of the horizon, "
        "against the reference's own, each >= 0 (1/(m/s)², 1/(rad/s)²).",
    )
    terminal_weights: Quintuple = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0),
        description="Extra weights on the last predicted state: the pose errors (in "
        "error_frame), speed and turn-rate errors, each >= 0.",
    )
    sqp_iterations: Annotated[PositiveInt, Field(le=MAX_SQP_ITERATIONS)] = Field(
        1,
        description=f"QPs per control step, 1 to {MAX_SQP_ITERATIONS}: 1, the real-time "
        "iteration; more rebuilds the step's QP about its new plan until it changes no torque "
        "by sqp_tolerance (QPs).",
    )
    sqp_tolerance: PositiveFloat = Field(
        1e-4, description="A QP changing no torque by more than this ends the step (N·m)."
    )
    R: Pair = Field(
        (0.1, 0.1),
        description="Diagonal weight of the [right, left] torque increments, each "
        f"{R_RANGE[0]:g} to {R_RANGE[1]:g} (1/(N·m)²).",
    )
    torque_limits: Limits = Field(
        Limits(min=[-0.5, -0.5], max=[0.5, 0.5]),
        description="Wheel torque limits {min: [right, left], max: [right, left]} (N·m).",
    )
    torque_increment_limits: Limits = Field(
        _unbounded(2),
        description="Limits on each step's torque change [right, left]; must allow 0 (N·m "
        "per step).",
    )
    output_limits: Limits = Field(
        _unbounded(3),
        description="Limits on the predicted pose [x, y, psi] over the horizon (m, m, rad).",
    )
    soft_output_limits: SoftOutputLimits | None = Field(
        None,
        description="null: output_limits are hard constraints; a mapping makes them soft, "
        "with one slack per limited output.",
    )
    linearise: Literal["shifted", "hold"] = Field(
        "shifted",
        description="Nominal trajectory the QP is linearised about: 'shifted', the previous "
        "plan shifted by one step; 'hold', u(k-1) held as the paper writes.",
    )

    # Field validators, not one after-model check: Pydantic skips a model's own checks when
    # any of its fields fails, and each problem of a file must be reported with the others.
    # Each raises the problems of its field (locations below the field) at once.

    @field_validator("control_horizon")
    @classmethod
    def _check_control_horizon(cls, value: int | None, info: ValidationInfo) -> int | None:
        horizon = info.data.get("horizon")  # absent when the horizon is not valid itself
        if value is not None and horizon is not None and value > horizon:
            _raise("MPC", [((), f"must be <= horizon (N = {horizon}; found {value})")])
        return value

    @field_validator("Q")
    @classmethod
    def _check_Q(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        issues: list[Issue] = [
            ((i,), f"every weight must be >= 0 (found {_num(q)})")
            for i, q in enumerate(value)
            if q < 0
        ]
        if max(value) <= 0:
            issues.append(((), "at least one weight must be > 0, or nothing is tracked"))
        _raise("MPC", issues)
        return value

    @field_validator("speed_weights", "terminal_weights")
    @classmethod
    def _check_weights(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        _raise(
            "MPC",
            [
                ((i,), f"every weight must be >= 0 (found {_num(q)})")
                for i, q in enumerate(value)
                if q < 0
            ],
        )
        return value

    @property
    def steps(self) -> int:
        """N: ``horizon``; a scenario's ``mpc`` always has it (:meth:`at_dt` sets the default)."""
        if self.horizon is None:
            raise ValueError("mpc.horizon is not set: take the MPC of a Scenario, or at_dt(dt)")
        return self.horizon

    @property
    def moves(self) -> int:
        """Nu: ``control_horizon``, or 6 (at most N) when it is not given."""
        if self.control_horizon is None:
            return min(DEFAULT_MOVES, self.steps)
        return self.control_horizon

    def at_dt(self, dt: float) -> MPC:
        """These settings with an unset ``horizon`` given its default at sample time ``dt``
        (s), ``checks.default_horizon``; ``horizon`` stays out of ``model_fields_set``, so
        :meth:`Scenario.file_data` leaves it unset. Check ``checks.horizon_issues`` first."""
        if self.horizon is not None:
            return self
        values = {**dict(self), "horizon": default_horizon(dt)}
        return MPC.model_construct(_fields_set=self.model_fields_set - {"horizon"}, **values)

    @field_validator("R")
    @classmethod
    def _check_R(cls, value: tuple[float, float]) -> tuple[float, float]:
        _raise(
            "MPC",
            [
                (
                    (i,),
                    "every weight must be > 0 (R > 0 keeps the QP strictly convex; found "
                    f"{_num(r)})",
                )
                for i, r in enumerate(value)
                if r <= 0
            ]
            + [
                (
                    (i,),
                    f"must be {R_RANGE[0]:g} to {R_RANGE[1]:g} (found {_num(r)}): R sets the "
                    "QP's conditioning against the pose weights Q; scale R and Q together",
                )
                for i, r in enumerate(value)
                if r > 0 and not R_RANGE[0] <= r <= R_RANGE[1]
            ],
        )
        return value

    @field_validator("torque_limits", "output_limits")
    @classmethod
    def _check_limits(cls, value: Limits, info: ValidationInfo) -> Limits:
        names = TORQUES if info.field_name == "torque_limits" else POSE
        _raise("MPC", _below(value.issues(str(info.field_name), names)))
        return value

    @field_validator("torque_increment_limits")
    @classmethod
    def _check_increment_limits(cls, value: Limits) -> Limits:
        label = "torque_increment_limits"
        issues = value.issues(label, TORQUES)
        if not issues:
            lo, hi = value.arrays(2, label)
            for i in range(2):
                for side, bad in (("min", lo[i] > 0), ("max", hi[i] < 0)):
                    if bad:
                        found = lo[i] if side == "min" else hi[i]
                        issues.append(
                            (
                                (label, side, i),
                                "must allow a zero increment (min <= 0 <= max), or holding "
                                f"the torque is infeasible (found {_num(found)})",
                            )
                        )
        _raise("MPC", _below(issues))
        return value

    @field_validator("soft_output_limits")
    @classmethod
    def _check_soft_output_limits(
        cls, value: SoftOutputLimits | None, info: ValidationInfo
    ) -> SoftOutputLimits | None:
        import numpy as np

        limits = info.data.get("output_limits")  # absent when the output limits are not valid
        if value is None or limits is None:
            return value
        lo, hi = limits.arrays(3, "output_limits")
        if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
            message = (
                "has no effect: every output limit is null; set mpc.output_limits or remove "
                "soft_output_limits"
            )
            _raise("MPC", [((), message)])
        return value

    def settings(self) -> MPCSettings:
        import numpy as np

        from formcli.model.mpc import MPCSettings, spread_starts

        tau_lo, tau_hi = self.torque_limits.arrays(2, "torque_limits")
        dtau_lo, dtau_hi = self.torque_increment_limits.arrays(2, "torque_increment_limits")
        y_lo, y_hi = self.output_limits.arrays(3, "output_limits")
        soft = self.soft_output_limits
        moves = self.moves
        return MPCSettings(
            horizon=self.steps,
            control_horizon=moves,
            Q=np.array(self.Q, dtype=float),
            R=np.array(self.R, dtype=float),
            tau_min=tau_lo,
            tau_max=tau_hi,
            dtau_min=dtau_lo,
            dtau_max=dtau_hi,
            y_min=y_lo,
            y_max=y_hi,
            linearise=self.linearise,
            slack_penalty=None if soft is None else soft.penalty,
            slack_linear_penalty=0.0 if soft is None else soft.linear_penalty,
            move_starts=None if self.move_blocking == "none" else spread_starts(self.steps, moves),
            error_frame=self.error_frame,
            speed_weights=np.array(self.speed_weights, dtype=float),
            terminal_weights=np.array(self.terminal_weights, dtype=float),
            sqp_iterations=self.sqp_iterations,
            sqp_tolerance=self.sqp_tolerance,
        )


class Simulation(_Model):
    """Sample time and length of the run."""

    dt: PositiveFloat = Field(
        0.05, description="Sample time h of the MPC and of the plant's Euler step, > 0 (s)."
    )
    duration: PositiveFloat = Field(
        20.0, description="Length of the run, a whole number of steps of dt, > 0 (s)."
    )

    @model_validator(mode="after")
    def _check(self) -> Simulation:
        ratio = self.duration / self.dt
        issues: list[Issue] = []
        if self.dt < MIN_DT:
            issues.append(
                (
                    ("dt",),
                    f"must be at least {MIN_DT:g} s: the log stamps messages in whole "
                    "nanoseconds, so shorter steps would share log times (found "
                    f"{_num(self.dt)})",
                )
            )
        if self.duration > MAX_DURATION:
            issues.append(
                (
                    ("duration",),
                    f"must be at most {MAX_DURATION:g} s, the span of the log's 64-bit "
                    f"nanosecond times (found {_num(self.duration)})",
                )
            )
        elif ratio < 0.5:
            issues.append(
                (
                    ("duration",),
                    f"must be at least one step of dt = {_num(self.dt)} s "
                    f"(found {_num(self.duration)})",
                )
            )
        elif ratio > MAX_STEPS + 0.5:
            issues.append(
                (
                    ("duration",),
                    f"asks for {ratio:.4g} steps of dt = {_num(self.dt)} s; at most {MAX_STEPS:,}",
                )
            )
        elif abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
            below = math.floor(ratio) * self.dt
            issues.append(
                (
                    ("duration",),
                    f"must be a whole number of steps of dt = {_num(self.dt)} s: "
                    f"{_num(self.duration)} s is {ratio:.4g} steps; use {_num(below)} or "
                    f"{_num(below + self.dt)}",
                )
            )
        _raise("Simulation", issues)
        return self

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))


SolverOptions = dict[str, float | int | str | bool]


class FallbackPolicy(_Model):
    """Solve a failed step's QP again with another solver (one instance per robot)."""

    fallback: str = Field(
        min_length=1, description="Solver that solves the failed QP again. Required."
    )
    options: SolverOptions = Field({}, description="The fallback solver's options.")
    then: Literal["abort", "hold"] = Field(
        "abort", description="What happens when the fallback fails too: 'abort' or 'hold'."
    )


def _policy_variant(value: Any) -> str:
    return "fallback_mapping" if isinstance(value, dict | FallbackPolicy) else "abort_or_hold"


OnFailure = Annotated[
    Union[  # noqa: UP007 - tagged members need the Union form
        # (errors.py names the mapping form in this member's errors, by its tag)
        Annotated[Literal["abort", "hold"], Tag("abort_or_hold")],
        Annotated[FallbackPolicy, Tag("fallback_mapping")],
    ],
    Discriminator(_policy_variant),
]


class SolverChoice(_Model):
    """The QP solver and what happens when a QP is not solved."""

    name: str = Field(
        "sdn",
        description="QP solver: sdn, osqp, proxsuite, cvxpy, a qpsolvers backend or a plugin "
        "(formcli solvers lists them); run --solver overrides it.",
    )
    options: SolverOptions = Field(
        {},
        description="Options passed to the solver (for sdn: method, atol, rtol, max_iter, dt0).",
    )
    on_failure: OnFailure = Field(
        "abort",
        description="When a QP is not solved: 'abort' stops the run (exit 3), 'hold' applies "
        "the previous torques, {fallback: NAME, options, then} solves it again with NAME.",
    )

    @property
    def fallback(self) -> FallbackPolicy | None:
        """The fallback policy, or None for ``abort`` and ``hold``."""
        return self.on_failure if isinstance(self.on_failure, FallbackPolicy) else None

    def policy_name(self) -> str:
        """``"abort"``, ``"hold"`` or ``"fallback:NAME"``."""
        fallback = self.fallback
        return str(self.on_failure) if fallback is None else f"fallback:{fallback.fallback}"


# ----------------------------------------------------------------- cross-section rules


class Noise(_Model):
    """Measurement noise: what each robot measures of its own pose and of its leader's is the
    true pose plus Gaussian noise, independent per robot, step and coordinate, drawn from
    ``seed`` (0: off)."""

    position_m: NonNegativeFloat = Field(
        0.0, description="Standard deviation of the noise on x and on y, >= 0 (m)."
    )
    heading_deg: NonNegativeFloat = Field(
        0.0, description="Standard deviation of the noise on the heading, >= 0 (deg)."
    )
    seed: Seed = Field(
        0, description=f"Seed of the noise's random draws, 0 to {MAX_SEED} (integer, no unit)."
    )


class Disturbance(_Model):
    """Torque disturbances: added to each wheel's torque in the plant, unknown to the
    controller: a constant ``bias_nm`` (right, left) and Gaussian white noise of standard
    deviation ``torque_nm``, independent per robot, step and wheel, drawn from ``seed``."""

    torque_nm: NonNegativeFloat = Field(
        0.0, description="Standard deviation of the white noise on each wheel torque (N·m)."
    )
    bias_nm: Pair = Field(
        (0.0, 0.0), description="Constant torque added to [right, left] wheels (N·m)."
    )
    seed: Seed = Field(
        0,
        description=f"Seed of the disturbance's random draws, 0 to {MAX_SEED} (integer, no unit).",
    )


class Safety(_Model):
    """What each robot's MPC keeps clear: the other robots and the obstacles (docs/SAFETY.md).

    Every safety row is soft with an exact L1 penalty: a slack ``s >= 0`` per kind of row
    (speed, turn rate, robots, obstacles) enters the rows and the cost ``penalty * s +
    s^2``; ``s`` stays 0 whenever the rows can be met and ``penalty`` exceeds their
    multipliers, and a slack in use is counted and logged.
    """

    avoid_robots: bool = Field(
        True,
        description="Keep every robot's predicted body clear of its neighbours' by margin_m "
        "(false: robots may pass through each other, as before this section existed).",
    )
    avoid_obstacles: bool = Field(
        True, description="Keep every robot's predicted body clear of the obstacles by margin_m."
    )
    margin_m: NonNegativeFloat = Field(
        DEFAULT_MARGIN,
        description="Clearance kept beyond the sum of the bodies' radii (robots) or the body's "
        "radius (obstacles), >= 0 (m).",
    )
    penalty: PositiveFloat = Field(
        DEFAULT_PENALTY,
        description="Weight of the L1 penalty on the slack of the soft safety and limit rows, "
        "> 0 (cost per m, m/s or rad/s); it must exceed the rows' multipliers, which grow "
        "with Q and the tracking error (docs/SAFETY.md), or a row that could be met is not.",
    )
    max_penalty: PositiveFloat | None = Field(
        None,
        description="Largest L1 penalty (cost per m, m/s or rad/s): a QP whose plan uses a "
        f"safety slack is solved again with the penalty raised {PENALTY_STEP:g}-fold at a "
        "time, up to this, while the slack stays in use and the solver converges (the "
        f"multipliers can exceed any fixed penalty); null: {DEFAULT_PENALTY_RANGE:g} x "
        "penalty; equal to penalty: never raised.",
    )
    neighbour_radius_m: PositiveFloat | None = Field(
        None,
        description="Robots whose centres are closer than this at the start of a step are "
        "its neighbours, with separation rows (m); null: twice the largest speed limit times "
        "the avoidance look-ahead, plus the largest two radii and the margin.",
    )
    max_neighbours: PositiveInt = Field(
        DEFAULT_MAX_NEIGHBOURS,
        description="Most neighbours (the nearest) with separation rows in one robot's QP, >= 1.",
    )
    lookahead_s: PositiveFloat = Field(
        DEFAULT_LOOKAHEAD_S,
        description="How far ahead over the horizon the separation and obstacle rows look, "
        "> 0; a horizon shorter than this is looked at whole (s).",
    )

    @model_validator(mode="after")
    def _penalty_range(self) -> Safety:
        if self.max_penalty is not None and self.max_penalty < self.penalty:
            raise ValueError(
                f"max_penalty ({self.max_penalty:g}) is below penalty ({self.penalty:g}): give "
                "a max_penalty of at least the penalty (equal: the penalty is never raised), or "
                "leave it out"
            )
        return self

    def penalty_range(self) -> tuple[float, float]:
        """The first and the largest L1 penalty of the safety slacks (``max_penalty``)."""
        top = self.max_penalty
        return self.penalty, DEFAULT_PENALTY_RANGE * self.penalty if top is None else top

    def neighbour_radius(self, robots: Sequence[Robot]) -> float:
        """``neighbour_radius_m``, or its default for ``robots`` (m)."""
        if self.neighbour_radius_m is not None:
            return self.neighbour_radius_m
        fastest = max(r.speed_limits[1] for r in robots)
        radii = sorted((r.radius for r in robots), reverse=True)[:2]
        return 2 * fastest * self.lookahead_s + sum(radii) + self.margin_m

    def lookahead_steps(self, horizon: int, dt: float) -> int:
        """Steps of the horizon (``horizon`` steps of ``dt`` s) the rows look at, >= 1."""
        return max(1, min(horizon, math.floor(self.lookahead_s / dt + 0.5)))


class Log(_Model):
    """How the run's log holds the steps."""

    layout: Literal["per_robot", "fleet"] = Field(
        "per_robot",
        description="per_robot (default): two records a robot and step on "
        "/robots/<name>/state and /solver, /tf and the 3D scene of every robot; fleet: one "
        "formcli.FleetStep a step on /fleet with every robot's state, torques and solver "
        "report as arrays, and one scene entity of all robots (large fleets; docs/FLEETS.md).",
    )


class Scenario(_Model):
    """A whole run: robots, formation, leader reference, MPC, simulation and solver."""

    name: Text = Field(
        "scenario",
        description="The scenario's name: shown in titles and the progress bar, stored in "
        "the log; the default log file is named after the file, not this.",
    )
    description: Text = Field(
        "", description="Free text for people; kept in the scenario copy attached to the log."
    )
    robots: list[Robot] = Field(
        min_length=1,
        max_length=MAX_ROBOTS,
        description=f"Every robot of the run, at least one, at most {MAX_ROBOTS}. Required.",
    )
    formation: Formation = Field(
        Formation(),
        description="Who follows whom; a robot that follows nobody is a root leader, "
        "tracking its own robots[].reference or leader_reference.",
    )
    leader_reference: LeaderReference = Field(
        StraightQuadratic(),
        description="The path of every root leader without its own robots[].reference, "
        "chosen by type: straight_quadratic (default), line, circle, waypoints or goal.",
    )
    mpc: MPC = Field(MPC(), description="Horizons, weights and limits, the same for every robot.")
    simulation: Simulation = Field(Simulation(), description="Sample time and duration.")
    solver: SolverChoice = Field(
        SolverChoice(), description="QP solver, its options and the failure policy."
    )
    noise: Noise = Field(
        Noise(), description="Measurement noise on the poses the robots measure (off: 0)."
    )
    disturbance: Disturbance = Field(
        Disturbance(), description="Torque disturbances in the plants (off: 0)."
    )
    safety: Safety = Field(
        Safety(), description="Avoidance of robots and obstacles, and the soft rows' penalty."
    )
    obstacles: list[Obstacle] = Field(
        [],
        description="Obstacles every robot keeps clear of, chosen by type: circle, polygon "
        "(convex), wall, moving_circle.",
    )
    log: Log = Field(Log(), description="How the log holds the steps: per robot or fleet.")

    @model_validator(mode="after")
    def _check_sections(self) -> Scenario:
        dt = self.simulation.dt
        horizon = horizon_issues(self.mpc.horizon, self.mpc.control_horizon, dt)
        horizon += run_length_issues(self.mpc.horizon, self.simulation)
        if not horizon:
            # The default horizon follows dt (checks.default_horizon). The model is frozen
            # and validated: its mpc is replaced once here, before anything reads it.
            object.__setattr__(self, "mpc", self.mpc.at_dt(dt))
        issues = graph_issues(
            [r.name for r in self.robots],
            self.formation.followers,
            [r.reference is not None for r in self.robots],
        )
        issues += torque_issues([r.initial_torque for r in self.robots], self.mpc.torque_limits)
        issues += horizon
        steps = self.mpc.horizon or default_horizon(dt)
        issues += reference_issues(self.leader_reference, self.simulation, steps)
        issues += root_reference_issues(
            list(self.robots), self.formation.followers, self.leader_reference, self.simulation
        )
        issues += obstacle_issues(list(self.robots), list(self.obstacles))
        issues += trail_issues(self.formation.followers, self.formation.convention)
        issues += schedule_issues(
            [r.name for r in self.robots],
            self.formation,
            self.reference_of(self.root) if not issues else None,
            [r.reference is not None for r in self.robots],
        )
        if not horizon:
            issues += problem_issues(
                list(self.robots), self.mpc, dt, self.safety, len(self.obstacles)
            )
        _raise("Scenario", issues)
        return self

    def warnings(self) -> list[Issue]:
        """Doubtful settings that are not errors, as ``(location, message)``: a ``dt`` too
        coarse for the default controller's tuning (``checks.horizon_warnings``), a first QP
        that is ill-conditioned (``problem_size.conditioning_warnings``), and what the robots
        cannot do safely (``safety_checks.safety_warnings``)."""
        from formcli.scenario.problem_size import SafetyRows, conditioning_warnings
        from formcli.scenario.safety_checks import safety_warnings

        given = "horizon" in self.mpc.model_fields_set  # (``MPC.at_dt``)
        dt = self.simulation.dt
        doubts = horizon_warnings(self.mpc.horizon if given else None, dt)
        robots, obstacles = len(self.robots), len(self.obstacles)
        safety_rows = SafetyRows.of(self.safety, robots, obstacles, self.mpc, dt)
        return (
            doubts
            + conditioning_warnings(list(self.robots), self.mpc, dt, safety_rows)
            + safety_warnings(self)
        )

    def file_data(self) -> dict[str, Any]:
        """The scenario as the data of a file (JSON types), with ``mpc.horizon`` null where
        the file left it unset: validated again, after ``simulation.dt`` changed too, the
        default horizon follows the new dt (a plain ``model_dump`` holds the steps of this
        one)."""
        data = self.model_dump(mode="json")
        if "horizon" not in self.mpc.model_fields_set:  # (``MPC.at_dt``)
            data["mpc"]["horizon"] = None
        return data

    @property
    def root(self) -> str:
        """Name of the first root leader (in file order)."""
        return self.roots[0]

    @property
    def roots(self) -> list[str]:
        """Names of the root leaders, the robots that follow nobody, in file order."""
        followers = {f.name for f in self.formation.followers}
        return [r.name for r in self.robots if r.name not in followers]

    def reference_of(self, name: str) -> LeaderReference:
        """The reference root leader ``name`` tracks: its own ``reference`` (a goal starting
        at its initial position unless the goal says otherwise), else ``leader_reference``."""
        from formcli.scenario.trajectory import Goal

        robot = self.robot(name)
        reference = self.leader_reference if robot.reference is None else robot.reference
        if isinstance(reference, Goal):
            start = robot.initial_state
            return reference.from_start((start.x, start.y))
        return reference

    def robot(self, name: str) -> Robot:
        return next(r for r in self.robots if r.name == name)

    def follower(self, name: str) -> Follower | None:
        """Robot ``name``'s entry of ``formation.followers``, None for a root leader (a scan
        of the list: in a loop over the robots, use :meth:`followers_by_name`)."""
        return next((f for f in self.formation.followers if f.name == name), None)

    def followers_by_name(self) -> dict[str, Follower]:
        """Follower name -> its entry of ``formation.followers`` (made anew at each call, in
        one pass: the model is frozen but ``model_copy(update=...)`` may change its lists)."""
        return {f.name: f for f in self.formation.followers}

    def control_order(self) -> Iterator[Robot]:
        """Robots with every leader before its followers (root first): at each place the
        first robot in file order whose leader is already placed. In O(R log R): the robots
        whose leader is placed wait in a heap by file index."""
        leader_of = {f.name: f.leader for f in self.formation.followers}
        followers: dict[str, list[int]] = {}
        ready: list[int] = []
        for i, robot in enumerate(self.robots):
            leader = leader_of.get(robot.name)
            if leader is None:
                ready.append(i)
            else:
                followers.setdefault(leader, []).append(i)
        heapq.heapify(ready)
        while ready:
            robot = self.robots[heapq.heappop(ready)]
            yield robot
            for i in followers.get(robot.name, ()):
                heapq.heappush(ready, i)


# ------------------------------------------------------------------------ reading files
