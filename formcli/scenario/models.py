"""The Pydantic models of a scenario file, with the rules of each field.

Units: metres, seconds, kilograms, newton-metres; angles in degrees in the file (``*_deg``
fields), radians inside the program. Every model forbids unknown keys and non-finite numbers.

The ``mpc`` rules are field validators, not a check after the whole section: Pydantic skips
such a check when any field of the section fails, which would hide a problem behind another
(the ``simulation`` rule reads ``dt`` and ``duration`` only; the rules across sections,
``checks``, run on the raw data when the file is not valid).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (
    BaseModel,
    Discriminator,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)

from ..formation import Convention
from ..limits import MAX_DURATION, MAX_ROBOTS, MAX_STEPS, MIN_DT
from ..mpc import MPCSettings
from ..robot import RobotParams
from ..strict_types import SCENARIO_CONFIG, Pair, Triple
from ..trajectory import LeaderReference, StraightQuadratic
from .checks import (
    POSE,
    TORQUES,
    Issue,
    _num,
    _raise,
    graph_issues,
    problem_issues,
    reference_issues,
    torque_issues,
)


class _Model(BaseModel):
    model_config = SCENARIO_CONFIG


class InitialState(_Model):
    """Robot state at t = 0."""

    x: float = 0.0  # m
    y: float = 0.0  # m
    heading_deg: float = 0.0  # deg, counter-clockwise from the x axis
    speed: float = 0.0  # m/s
    omega: float = 0.0  # rad/s

    def vector(self) -> np.ndarray:
        """``[x, y, psi, u, omega]`` (5,), psi in rad."""
        return np.array([self.x, self.y, np.deg2rad(self.heading_deg), self.speed, self.omega])


class Robot(_Model):
    """One differential-drive robot (defaults: the paper's robot)."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    mass: PositiveFloat = 2.0  # kg
    wheel_radius: PositiveFloat = 0.05  # m
    half_axle: PositiveFloat = 0.05  # m
    inertia: PositiveFloat = 1.0  # kg m^2
    initial_state: InitialState = InitialState()
    initial_torque: Pair = (0.0, 0.0)  # N m, (right, left) before t = 0

    def params(self) -> RobotParams:
        return RobotParams(self.mass, self.wheel_radius, self.half_axle, self.inertia)


class Follower(_Model):
    """A follower keeps ``distance`` and ``angle_deg`` to its ``leader``."""

    name: str
    leader: str
    distance: PositiveFloat  # m, L_d
    angle_deg: float  # deg, Psi_d, measured as the formation's convention says


class Formation(_Model):
    convention: Convention = "lateral"
    followers: list[Follower] = []


class Limits(_Model):
    """Lower and upper limits; ``null`` leaves that side unbounded."""

    min: list[float | None]
    max: list[float | None]

    def arrays(self, size: int, label: str) -> tuple[np.ndarray, np.ndarray]:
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

    penalty: PositiveFloat  # quadratic weight on the slack
    linear_penalty: NonNegativeFloat = 0.0  # linear weight on the slack


class MPC(_Model):
    """MPC settings shared by every robot."""

    horizon: PositiveInt = 10  # N, steps
    control_horizon: PositiveInt = 3  # Nu, steps
    Q: Triple = (100.0, 500.0, 0.1)  # weights on x, y, psi errors
    R: Pair = (0.1, 0.1)  # weights on torque increments
    torque_limits: Limits = Limits(min=[-0.5, -0.5], max=[0.5, 0.5])  # N m (right, left)
    torque_increment_limits: Limits = _unbounded(2)  # N m per step
    output_limits: Limits = _unbounded(3)  # m, m, rad on the pose
    soft_output_limits: SoftOutputLimits | None = None  # None: output limits are hard
    linearise: Literal["shifted", "hold"] = "shifted"

    # Field validators, not one after-model check: Pydantic skips a model's own checks when
    # any of its fields fails, and each problem of a file must be reported with the others.
    # Each raises the problems of its field (locations below the field) at once.

    @field_validator("control_horizon")
    @classmethod
    def _check_control_horizon(cls, value: int, info: ValidationInfo) -> int:
        horizon = info.data.get("horizon")  # absent when the horizon is not valid itself
        if horizon is not None and value > horizon:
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
        tau_lo, tau_hi = self.torque_limits.arrays(2, "torque_limits")
        dtau_lo, dtau_hi = self.torque_increment_limits.arrays(2, "torque_increment_limits")
        y_lo, y_hi = self.output_limits.arrays(3, "output_limits")
        soft = self.soft_output_limits
        return MPCSettings(
            horizon=self.horizon,
            control_horizon=self.control_horizon,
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
        )


class Simulation(_Model):
    dt: PositiveFloat = 0.05  # s, sample time h
    duration: PositiveFloat = 20.0  # s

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

    fallback: str = Field(min_length=1)  # solver name
    options: SolverOptions = {}  # the fallback solver's options
    then: Literal["abort", "hold"] = "abort"  # when the fallback fails too


def _policy_variant(value: Any) -> str:
    return "fallback_mapping" if isinstance(value, dict | FallbackPolicy) else "abort_or_hold"


OnFailure = Annotated[
    Union[  # noqa: UP007 - tagged members need the Union form
        Annotated[Literal["abort", "hold"], Tag("abort_or_hold")],
        Annotated[FallbackPolicy, Tag("fallback_mapping")],
    ],
    Discriminator(_policy_variant),
]


class SolverChoice(_Model):
    name: str = "sdn"
    options: SolverOptions = {}
    on_failure: OnFailure = "abort"

    @property
    def fallback(self) -> FallbackPolicy | None:
        """The fallback policy, or None for ``abort`` and ``hold``."""
        return self.on_failure if isinstance(self.on_failure, FallbackPolicy) else None

    def policy_name(self) -> str:
        """``"abort"``, ``"hold"`` or ``"fallback:NAME"``."""
        fallback = self.fallback
        return str(self.on_failure) if fallback is None else f"fallback:{fallback.fallback}"


# ----------------------------------------------------------------- cross-section rules


class Scenario(_Model):
    """A whole run: robots, formation, leader reference, MPC, simulation and solver."""

    name: str = "scenario"
    description: str = ""
    robots: list[Robot] = Field(min_length=1, max_length=MAX_ROBOTS)
    formation: Formation = Formation()
    leader_reference: LeaderReference = StraightQuadratic()
    mpc: MPC = MPC()
    simulation: Simulation = Simulation()
    solver: SolverChoice = SolverChoice()

    @model_validator(mode="after")
    def _check_sections(self) -> Scenario:
        issues = graph_issues([r.name for r in self.robots], self.formation.followers)
        issues += torque_issues([r.initial_torque for r in self.robots], self.mpc.torque_limits)
        issues += reference_issues(self.leader_reference, self.simulation, self.mpc.horizon)
        issues += problem_issues(list(self.robots), self.mpc, self.simulation.dt)
        _raise("Scenario", issues)
        return self

    @property
    def root(self) -> str:
        """Name of the root leader."""
        followers = {f.name for f in self.formation.followers}
        return next(r.name for r in self.robots if r.name not in followers)

    def robot(self, name: str) -> Robot:
        return next(r for r in self.robots if r.name == name)

    def follower(self, name: str) -> Follower | None:
        return next((f for f in self.formation.followers if f.name == name), None)

    def control_order(self) -> Iterator[Robot]:
        """Robots with every leader before its followers (root first)."""
        done: set[str] = set()
        pending = list(self.robots)
        while pending:
            for robot in pending:
                f = self.follower(robot.name)
                if f is None or f.leader in done:
                    done.add(robot.name)
                    pending.remove(robot)
                    yield robot
                    break


# ------------------------------------------------------------------------ reading files
