"""Scenario files: YAML validated by Pydantic v2 models.

Units: metres, seconds, kilograms, newton-metres; angles in degrees in the file (``*_deg``
fields), radians inside the program. Unknown keys and non-finite numbers are errors; an
unbounded limit is written ``null``. ``formcli schema`` prints the JSON Schema.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PositiveFloat,
    PositiveInt,
    ValidationError,
    model_validator,
)

from .errors import ScenarioError
from .formation import Convention
from .mpc import MPCSettings
from .robot import RobotParams
from .trajectory import LeaderReference, StraightQuadratic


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


def _unbounded(size: int) -> Limits:
    return Limits(min=[None] * size, max=[None] * size)


class MPC(_Model):
    """MPC settings shared by every robot."""

    horizon: PositiveInt = 10  # N, steps
    control_horizon: PositiveInt = 3  # Nu, steps
    Q: tuple[float, float, float] = (100.0, 500.0, 0.1)  # weights on x, y, psi errors
    R: tuple[float, float] = (0.1, 0.1)  # weights on torque increments
    torque_limits: Limits = Limits(min=[-0.5, -0.5], max=[0.5, 0.5])  # N m (right, left)
    torque_increment_limits: Limits = _unbounded(2)  # N m per step
    output_limits: Limits = _unbounded(3)  # m, m, rad on the pose
    linearise: Literal["shifted", "hold"] = "shifted"

    @model_validator(mode="after")
    def _check(self) -> MPC:
        if self.control_horizon > self.horizon:
            raise ValueError("control_horizon: must be <= horizon (N)")
        if min(self.Q) < 0:
            raise ValueError("Q: every weight must be >= 0")
        if min(self.R) <= 0:
            raise ValueError("R: every weight must be > 0 (R > 0 keeps the QP strictly convex)")
        for label, limits, size in (
            ("torque_limits", self.torque_limits, 2),
            ("torque_increment_limits", self.torque_increment_limits, 2),
            ("output_limits", self.output_limits, 3),
        ):
            lo, hi = limits.arrays(size, label)
            if np.any(lo > hi):
                raise ValueError(f"{label}: every min must be <= its max")
        return self

    def settings(self) -> MPCSettings:
        tau_lo, tau_hi = self.torque_limits.arrays(2, "torque_limits")
        dtau_lo, dtau_hi = self.torque_increment_limits.arrays(2, "torque_increment_limits")
        y_lo, y_hi = self.output_limits.arrays(3, "output_limits")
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
        )


class Simulation(_Model):
    dt: PositiveFloat = 0.05  # s, sample time h
    duration: PositiveFloat = 20.0  # s

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))


class SolverChoice(_Model):
    name: str = "sdn"
    options: dict[str, float | int | str | bool] = {}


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
    def _check_graph(self) -> Scenario:
        names = [r.name for r in self.robots]
        if len(set(names)) != len(names):
            raise ValueError("robot names must be unique")
        followers = {f.name: f for f in self.formation.followers}
        for f in self.formation.followers:
            if f.name not in names:
                raise ValueError(f"follower '{f.name}' is not one of the robots")
            if f.leader not in names:
                raise ValueError(f"follower '{f.name}' follows '{f.leader}', which is not a robot")
        roots = [n for n in names if n not in followers]
        if len(roots) != 1:
            raise ValueError(
                "exactly one robot must be the root leader (not listed as a follower); "
                f"found {len(roots)}: {', '.join(roots) or 'none'}"
            )
        for name in followers:
            seen = {name}
            current = name
            while current in followers:
                current = followers[current].leader
                if current in seen:
                    raise ValueError(f"the leader chain from '{name}' loops back on itself")
                seen.add(current)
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


def load_scenario(path: str | Path) -> tuple[Scenario, str]:
    """Read and validate a scenario file; returns the model and the file's text.

    Raises
    ------
    ScenarioError
        The file is missing, not YAML, or fails validation (every error of the file).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(path, ["the file does not exist; check the path"]) from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ScenarioError(path, [f"cannot be read as a text file ({exc})"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(path, [f"is not valid YAML: {exc}"]) from None
    if not isinstance(data, dict):
        raise ScenarioError(path, ["must be a YAML mapping with keys such as robots, mpc"])
    try:
        return Scenario.model_validate(data), text
    except ValidationError as exc:
        raise ScenarioError.from_validation(path, exc) from None
