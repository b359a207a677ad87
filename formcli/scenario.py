"""Scenario files: YAML validated by Pydantic v2 models.

Units: metres, seconds, kilograms, newton-metres; angles in degrees in the file (``*_deg``
fields), radians inside the program. Unknown keys and non-finite numbers are errors; an
unbounded limit is written ``null``. ``formcli schema`` prints the JSON Schema.

Files are read with a safe YAML loader only (no tags that build Python objects, nothing is
evaluated), keeping the line and column of every key, so that each problem is reported as
``FILE:LINE:COLUMN: field.path: what is wrong (found ...)``, every problem of a file at once.

Rules beyond the field types (each error names the field it is about):

- robots: unique names; mass, wheel radius, half axle and inertia > 0; initial torques
  inside ``mpc.torque_limits``;
- formation: each follower is a robot, listed once, whose leader is another robot; no cycles;
  exactly one robot, the root leader, follows nobody (several roots are an error: add the
  others to ``formation.followers``);
- mpc: ``1 <= control_horizon <= horizon``; Q >= 0 and not all zero, R > 0; each limit has
  one value per input or output, every ``min`` below its ``max``; the increment limits allow a
  zero increment; ``soft_output_limits`` needs a finite output limit;
- simulation: ``dt`` and ``duration`` > 0, the duration a whole number of steps (at most
  10,000,000 steps);
- leader_reference: finite poses over the whole run, horizon included. A ``waypoints`` path
  shorter than ``duration * speed`` is allowed: the reference stops at the last point and
  holds it, at the last segment's heading;
- solver: ``on_failure`` is ``abort`` (default), ``hold`` or ``{fallback: NAME, options:
  {...}, then: abort | hold}``. Whether the solvers are installed is checked when the file is
  used (:meth:`ScenarioFile.solver_problems`); with ``read_scenario(check_solvers=True)``, a
  file rejected for any problem also has its known solvers' options checked, so that an
  option a solver rejects is reported with the rest.

The ``mpc`` rules are field validators, not a check after the whole section: Pydantic skips
such a check when any field of the section fails, which would hide a problem behind another
(the ``simulation`` rule reads ``dt`` and ``duration`` only; the rules across sections run on
the raw data when the file is not valid).
"""

from __future__ import annotations

import copy
import math
import types
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Tag,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from . import yaml_positions
from .errors import RULE_ERROR, Problem, ScenarioError, problems_from_validation
from .formation import Convention
from .mpc import MPCSettings
from .robot import RobotParams
from .trajectory import LeaderReference, StraightQuadratic

MAX_STEPS = 10_000_000
"""Most control steps a scenario may ask for (duration / dt)."""

Loc = tuple[Hashable, ...]
Issue = tuple[Loc, str]


def _raise(title: str, issues: list[Issue]) -> None:
    """Raise every issue at once as a ``ValidationError`` (one line error per field)."""
    if not issues:
        return
    details = [
        InitErrorDetails(
            type=PydanticCustomError(RULE_ERROR, "{message}", {"message": message}),
            loc=loc,
            input=None,
        )
        for loc, message in issues
    ]
    raise ValidationError.from_exception_data(title, details)


def _num(value: float) -> str:
    return f"{value:g}"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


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
    initial_torque: tuple[float, float] = (0.0, 0.0)  # N m, (right, left) before t = 0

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


_TORQUES = ("right", "left")
_POSE = ("x", "y", "psi")


class MPC(_Model):
    """MPC settings shared by every robot."""

    horizon: PositiveInt = 10  # N, steps
    control_horizon: PositiveInt = 3  # Nu, steps
    Q: tuple[float, float, float] = (100.0, 500.0, 0.1)  # weights on x, y, psi errors
    R: tuple[float, float] = (0.1, 0.1)  # weights on torque increments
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
        names = _TORQUES if info.field_name == "torque_limits" else _POSE
        _raise("MPC", _below(value.issues(str(info.field_name), names)))
        return value

    @field_validator("torque_increment_limits")
    @classmethod
    def _check_increment_limits(cls, value: Limits) -> Limits:
        label = "torque_increment_limits"
        issues = value.issues(label, _TORQUES)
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
        if ratio < 0.5:
            issues.append(
                (
                    ("duration",),
                    f"must be at least one step of dt = {_num(self.dt)} s "
                    f"(found {_num(self.duration)})",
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
        elif round(ratio) > MAX_STEPS:
            issues.append(
                (
                    ("duration",),
                    f"asks for {round(ratio):,} steps of dt = {_num(self.dt)} s; at most "
                    f"{MAX_STEPS:,}",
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


def _listing(names: set[str], most: int = 8) -> str:
    """``robots: a, b, c`` (sorted; the first ``most`` and a count of the others)."""
    ordered = sorted(names)
    shown = ", ".join(ordered[:most])
    more = len(ordered) - most
    return f"robots: {shown}" + (f" and {more} more" if more > 0 else "")


def _graph_issues(robot_names: list[str], formation: list[Follower]) -> list[Issue]:
    """Unique names, followers that are robots with a leader that is one, no cycles, one root."""
    issues: list[Issue] = []
    first: dict[str, int] = {}
    for i, name in enumerate(robot_names):
        if name in first:
            issues.append(
                (
                    ("robots", i, "name"),
                    f"robot names must be unique: '{name}' is also robots.{first[name]}.name",
                )
            )
        else:
            first[name] = i
    names = set(first)
    followers: dict[str, int] = {}
    for j, f in enumerate(formation):
        where = ("formation", "followers", j)
        if f.name not in names:
            issues.append(
                (
                    (*where, "name"),
                    f"follower '{f.name}' is not one of the robots ({_listing(names)})",
                )
            )
        elif f.name in followers:
            issues.append(
                (
                    (*where, "name"),
                    f"'{f.name}' is listed twice as a follower (also formation.followers."
                    f"{followers[f.name]}); a robot follows one leader",
                )
            )
        else:
            followers[f.name] = j
        if f.leader not in names:
            issues.append(
                (
                    (*where, "leader"),
                    f"follower '{f.name}' follows '{f.leader}', which is not a robot "
                    f"({_listing(names)})",
                )
            )
    leader_of = {
        f.name: f.leader
        for j, f in enumerate(formation)
        if followers.get(f.name) == j and f.leader in names
    }
    reported: set[str] = set()
    for name, j in followers.items():
        chain = [name]
        current = name
        while current in leader_of and current not in reported:
            current = leader_of[current]
            if current in chain:
                loop = chain[chain.index(current) :] + [current]
                reported.update(loop)
                issues.append(
                    (
                        ("formation", "followers", j, "leader"),
                        "the leader chain loops back on itself: "
                        + " -> ".join(f"'{n}'" for n in loop)
                        + "; every chain must end at the root leader",
                    )
                )
                break
            chain.append(current)
    roots = [i for i, n in enumerate(robot_names) if n not in followers and first[n] == i]
    if not roots:
        issues.append(
            (
                ("formation", "followers"),
                "exactly one robot must be the root leader (not listed as a follower); found 0",
            )
        )
    for i in roots[1:]:
        issues.append(
            (
                ("robots", i, "name"),
                f"exactly one robot must be the root leader (not listed as a follower); found "
                f"{len(roots)}: {', '.join(robot_names[k] for k in roots)}. Add "
                f"'{robot_names[i]}' to formation.followers with its leader, distance and "
                "angle_deg",
            )
        )
    return issues


def _torque_issues(torques: list[tuple[float, float]], limits: Limits) -> list[Issue]:
    """Every robot's initial torques inside the torque limits."""
    if limits.issues("torque_limits", _TORQUES):
        return []
    lo, hi = limits.arrays(2, "torque_limits")
    issues: list[Issue] = []
    for i, torque in enumerate(torques):
        for j, tau in enumerate(torque):
            if not lo[j] <= tau <= hi[j]:
                issues.append(
                    (
                        ("robots", i, "initial_torque", j),
                        f"must be inside mpc.torque_limits [{_num(lo[j])}, {_num(hi[j])}] N·m "
                        f"({_TORQUES[j]} wheel; found {_num(tau)})",
                    )
                )
    return issues


def _reference_issues(reference: Any, simulation: Simulation, horizon: int) -> list[Issue]:
    """Finite reference poses at every time the run and its horizon look at."""
    last = simulation.steps + horizon  # the horizon looks past the last step
    if last <= 100_000:
        k = np.arange(last + 1)
    else:
        k = np.unique(np.linspace(0, last, 100_001).round())
    with np.errstate(all="ignore"):
        poses = reference.poses(k * simulation.dt)
    bad = ~np.all(np.isfinite(poses), axis=1)
    if not np.any(bad):
        return []
    t = float(k[np.argmax(bad)] * simulation.dt)
    return [
        (
            ("leader_reference",),
            f"the reference pose is not a finite number at t = {t:g} s (the run and its "
            f"horizon reach {last * simulation.dt:g} s); reduce its parameters or the duration",
        )
    ]


class _Unusable(Exception):
    """The raw data a rule reads is not valid on its own."""


_ADAPTERS: dict[Any, TypeAdapter] = {}


def _valid(annotation: Any, value: Any) -> Any:
    if annotation not in _ADAPTERS:
        _ADAPTERS[annotation] = TypeAdapter(annotation)
    try:
        return _ADAPTERS[annotation].validate_python(value)
    except ValidationError:
        raise _Unusable from None


def _raw(data: Any, *path: Hashable, default: Any = None) -> Any:
    for part in path:
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, dict):
            return default
        else:
            raise _Unusable
    return data


_Name = Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
_Finite = Annotated[float, Field(allow_inf_nan=False)]
_Torque = tuple[_Finite, _Finite]


def _raw_robots(data: Any) -> list:
    robots = _raw(data, "robots")
    if not isinstance(robots, list) or not all(isinstance(r, dict) for r in robots):
        raise _Unusable
    return robots


def _graph_inputs_from_data(data: Any) -> tuple:
    names = [_valid(_Name, r.get("name")) for r in _raw_robots(data)]
    followers = _valid(list[Follower], _raw(data, "formation", "followers", default=[]))
    return names, followers


def _torque_inputs_from_data(data: Any) -> tuple:
    torques = [_valid(_Torque, r.get("initial_torque", (0.0, 0.0))) for r in _raw_robots(data)]
    limits = _raw(data, "mpc", "torque_limits", default=MPC.model_fields["torque_limits"].default)
    return torques, _valid(Limits, limits)


def _reference_inputs_from_data(data: Any) -> tuple:
    reference = _valid(LeaderReference, _raw(data, "leader_reference", default={}))
    simulation = _valid(Simulation, _raw(data, "simulation", default={}))
    horizon = _valid(PositiveInt, _raw(data, "mpc", "horizon", default=MPC().horizon))
    return reference, simulation, horizon


@dataclass(frozen=True)
class _Rule:
    """A rule across sections: ``check(*inputs)``, with its inputs read from a valid scenario
    or, when the scenario as a whole is not valid, from the raw data (``_Unusable`` when the
    parts it reads are not valid either)."""

    check: Callable[..., list[Issue]]
    from_model: Callable[[Any], tuple]
    from_data: Callable[[Any], tuple]


_CROSS_RULES = (
    _Rule(
        _graph_issues,
        lambda s: ([r.name for r in s.robots], s.formation.followers),
        _graph_inputs_from_data,
    ),
    _Rule(
        _torque_issues,
        lambda s: ([r.initial_torque for r in s.robots], s.mpc.torque_limits),
        _torque_inputs_from_data,
    ),
    _Rule(
        _reference_issues,
        lambda s: (s.leader_reference, s.simulation, s.mpc.horizon),
        _reference_inputs_from_data,
    ),
)


class Scenario(_Model):
    """A whole run: robots, formation, leader reference, MPC, simulation and solver."""

    name: str = "scenario"
    description: str = ""
    robots: list[Robot] = Field(min_length=1)
    formation: Formation = Formation()
    leader_reference: LeaderReference = StraightQuadratic()
    mpc: MPC = MPC()
    simulation: Simulation = Simulation()
    solver: SolverChoice = SolverChoice()

    @model_validator(mode="after")
    def _check_sections(self) -> Scenario:
        issues: list[Issue] = []
        for rule in _CROSS_RULES:
            issues += rule.check(*rule.from_model(self))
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


@dataclass(frozen=True)
class ScenarioFile:
    """A scenario file read and validated, with the positions of its keys.

    Attributes
    ----------
    path : Path
    text : str
        The file's text, as read.
    scenario : Scenario
    located : yaml_positions.Located
        The parsed document with the line and column of every key.
    """

    path: Path
    text: str
    scenario: Scenario
    located: yaml_positions.Located

    def problem(self, loc: Sequence[Hashable], message: str) -> Problem:
        """A problem about the field at ``loc`` (a path in the file), located in the file."""
        loc = tuple(loc)
        position = self.located.position(loc)
        return Problem(
            message,
            ".".join(str(p) for p in loc),
            None if position is None else position.line,
            None if position is None else position.column,
        )

    def error(self, loc: Sequence[Hashable], message: str) -> ScenarioError:
        """A ``ScenarioError`` with one problem about the field at ``loc``."""
        return ScenarioError(self.path, [self.problem(loc, message)])

    def solver_problems(self, override: str | None = None) -> list[Problem]:
        """Solver names of the file that no installed solver has (built in or entry point).

        ``override`` replaces ``solver.name`` (the ``--solver`` option); it is not a key of
        the file and is not checked here.
        """
        return _solver_name_problems(self.located, override)


def _solver_name_problems(located: yaml_positions.Located, override: str | None) -> list[Problem]:
    """Unknown solver names at ``solver.name`` and ``solver.on_failure.fallback`` (raw data)."""
    from solvers import registered_solvers

    known = registered_solvers()
    listing = ", ".join(sorted(known))
    solver = located.data.get("solver") if isinstance(located.data, dict) else None
    if not isinstance(solver, dict):
        return []
    policy = solver.get("on_failure")
    names = [] if override is not None else [(("solver", "name"), solver.get("name", "sdn"))]
    if isinstance(policy, dict):
        names.append((("solver", "on_failure", "fallback"), policy.get("fallback")))
    problems = []
    for loc, name in names:
        if isinstance(name, str) and name and name not in known:
            position = located.position(loc)
            problems.append(
                Problem(
                    f"unknown solver '{name}'; registered solvers: {listing}",
                    ".".join(loc),
                    None if position is None else position.line,
                    None if position is None else position.column,
                )
            )
    return problems


def _solver_option_problems(located: yaml_positions.Located, override: str | None) -> list[Problem]:
    """Options that the file's known solvers reject (``solver.options`` and
    ``solver.on_failure.options``, from the raw data), or that make them fail at a first
    solve; solvers the file names that cannot be loaded here are reported at their name.

    Makes each named solver and solves a one-variable QP with it, so it is only called for a
    file that is rejected anyway: a valid file's solvers are checked when the run sets them up.
    """
    from solvers import registered_solvers

    from .closed_loop import check_solver
    from .errors import SolverSetupError

    solver = located.data.get("solver") if isinstance(located.data, dict) else None
    if not isinstance(solver, dict):
        return []
    checks: list[tuple[Any, Any, Loc, Loc]] = []
    if override is None:
        name = solver.get("name", "sdn")
        checks.append((name, solver.get("options", {}), ("solver", "name"), ("solver", "options")))
    policy = solver.get("on_failure")
    if isinstance(policy, dict):
        where = ("solver", "on_failure")
        name, options = policy.get("fallback"), policy.get("options", {})
        checks.append((name, options, (*where, "fallback"), (*where, "options")))
    known = registered_solvers()
    problems = []
    for name, options, name_loc, options_loc in checks:
        if not isinstance(name, str) or name not in known:
            continue  # an unknown name is reported by _solver_name_problems
        try:
            valid = _valid(SolverOptions, options)
        except _Unusable:
            continue  # reported by the validation
        try:
            check_solver(name, dict(valid), name_loc, options_loc)
        except SolverSetupError as exc:
            loc = name_loc if exc.loc is None else exc.loc
            position = located.position(loc)
            problems.append(
                Problem(
                    exc.message,
                    ".".join(str(p) for p in loc),
                    None if position is None else position.line,
                    None if position is None else position.column,
                )
            )
    return problems


def read_scenario(
    path: str | Path, check_solvers: bool = False, solver_override: str | None = None
) -> ScenarioFile:
    """Read and validate a scenario file, keeping the positions of its keys.

    Parameters
    ----------
    path : str or Path
    check_solvers : bool
        Also report solver names (``solver.name``, ``solver.on_failure.fallback``) that no
        installed solver has, with the other problems of the file; when the file has any
        problem, also the options its known solvers reject (``solver.options``,
        ``solver.on_failure.options``), so that no problem hides another.
    solver_override : str, optional
        The solver that replaces ``solver.name`` (``--solver``): its name is then not checked.

    Raises
    ------
    ScenarioError
        The file is missing, not YAML, or fails validation (every problem of the file, each
        with its line and column).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(path, ["the file does not exist; check the path"]) from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError, OSError) as exc:
        raise ScenarioError(path, [f"cannot be read as a text file ({exc})"]) from None
    try:
        located = yaml_positions.load(text)
    except yaml_positions.YAMLSyntaxError as exc:
        line = None if exc.position is None else exc.position.line
        column = None if exc.position is None else exc.position.column
        raise ScenarioError(
            path, [Problem(f"is not valid YAML: {exc.message}", "", line, column)]
        ) from None
    except yaml_positions.TooLargeError as exc:
        raise ScenarioError(path, [str(exc)]) from None
    data = located.data
    if not isinstance(data, dict):
        raise ScenarioError(
            path,
            [
                Problem(
                    "must be a YAML mapping with keys such as robots, mpc (found "
                    f"{'an empty file' if data is None else type(data).__name__})",
                    "",
                    1,
                    1,
                )
            ],
        )
    problems = [
        Problem(
            f"duplicate key (first at line {d.first.line}); YAML would keep only the last one",
            ".".join(str(p) for p in d.path),
            d.again.line,
            d.again.column,
        )
        for d in located.duplicates
    ]
    problems += _validation_problems(data, located)
    if check_solvers:
        problems += _solver_name_problems(located, solver_override)
        if problems:  # rejected anyway: the options of its known solvers go with the rest
            problems += _solver_option_problems(located, solver_override)
    if problems:
        raise ScenarioError(path, problems)
    return ScenarioFile(path, text, Scenario.model_validate(data), located)


def load_scenario(path: str | Path) -> tuple[Scenario, str]:
    """Read and validate a scenario file; returns the model and the file's text.

    Raises
    ------
    ScenarioError
        The file is missing, not YAML, or fails validation (every error of the file).
    """
    file = read_scenario(path)
    return file.scenario, file.text


def _validation_problems(data: dict, located: yaml_positions.Located) -> list[Problem]:
    """Every problem Pydantic and the rules find in ``data``, or [] when it is valid.

    Pydantic skips a model's own checks when one of its fields fails, so two more passes
    keep a file's problems together: the data is validated again without its unknown keys
    (so that an unknown key does not hide the checks of its section), and each rule across
    sections runs on whatever parts of the raw data it reads that are valid on their own.
    """
    known = _known_keys(data)
    try:
        Scenario.model_validate(data)
    except ValidationError as exc:
        first = exc
    else:
        return []
    problems = problems_from_validation(first, located, known)
    extra = [e for e in first.errors() if e["type"] == "extra_forbidden"]
    if extra:
        stripped = copy.deepcopy(data)
        for err in extra:
            _delete(stripped, located.resolve(err["loc"])[0])
        try:
            Scenario.model_validate(stripped)
        except ValidationError as again:
            problems += [
                p
                for p in problems_from_validation(again, located, known)
                if p.location and not p.message.startswith("unknown key")
            ]
    else:
        stripped = data
    issues: list[Issue] = []
    for rule in _CROSS_RULES:
        try:
            inputs = rule.from_data(stripped)
        except _Unusable:
            continue
        issues += rule.check(*inputs)
    try:
        _raise("Scenario", issues)
    except ValidationError as rules:
        problems += problems_from_validation(rules, located, known)
    unique: dict[tuple, Problem] = {}
    for p in problems:
        unique.setdefault((p.location, p.message), p)
    return list(unique.values())


def _delete(data: Any, path: Loc) -> None:
    for part in path[:-1]:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return
    if isinstance(data, dict):
        data.pop(path[-1], None)


# ------------------------------------------------------------------ keys of the schema


def _known_keys(data: Any) -> Callable[[Loc], list[str] | None]:
    """``keys(path)``: the keys allowed in the mapping at ``path`` of the file ``data``."""

    def keys(path: Loc) -> list[str] | None:
        annotation: Any = Scenario
        value = data
        for part in path:
            if isinstance(part, int):
                annotation = _element(annotation)
            else:
                model = _model_of(annotation, value)
                if model is None or part not in model.model_fields:
                    return None
                annotation = model.model_fields[part].annotation
            try:
                value = value[part]
            except (KeyError, IndexError, TypeError):
                value = None
        model = _model_of(annotation, value)
        return None if model is None else list(model.model_fields)

    return keys


def _element(annotation: Any) -> Any:
    origin = get_origin(annotation)
    if origin is Annotated:
        return _element(get_args(annotation)[0])
    if origin in (list, tuple):
        return get_args(annotation)[0]
    if origin in (Union, types.UnionType):
        for member in get_args(annotation):
            element = _element(member)
            if element is not None:
                return element
    return None


def _model_of(annotation: Any, value: Any) -> type[BaseModel] | None:
    origin = get_origin(annotation)
    if origin is Annotated:
        return _model_of(get_args(annotation)[0], value)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if origin in (Union, types.UnionType):
        models = [m for a in get_args(annotation) if (m := _model_of(a, value)) is not None]
        if len(models) == 1:
            return models[0]
        kind = value.get("type") if isinstance(value, dict) else None
        for model in models:
            field = model.model_fields.get("type")
            if field is not None and field.default == kind:
                return model
    return None
