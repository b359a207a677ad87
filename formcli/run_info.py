"""What a run log records about its run before the first step (``RunInfo``)."""

from __future__ import annotations

import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from . import __version__
from .closed_loop import ClosedLoop
from .records import RobotInfo, RunInfo
from .scenario import Scenario

VERSIONED_PACKAGES = ("formcli", "numpy", "scipy", "osqp", "qpsolvers", "mcap", "pydantic")


def versions() -> dict[str, str]:
    """Python's and the main packages' versions, stored in every log."""
    found = {"python": sys.version.split()[0]}
    for package in VERSIONED_PACKAGES:
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = __version__ if package == "formcli" else "not installed"
    return found


def run_info(scenario: Scenario, text: str, path: Path, loop: ClosedLoop, steps: int) -> RunInfo:
    """The log's header for ``loop`` running ``scenario`` (read from ``path`` as ``text``)."""
    robots = []
    for robot in scenario.robots:
        follower = scenario.follower(robot.name)
        robots.append(
            RobotInfo(
                name=robot.name,
                role="leader" if follower is None else "follower",
                leader=None if follower is None else follower.leader,
                mass=robot.mass,
                wheel_radius=robot.wheel_radius,
                half_axle=robot.half_axle,
                inertia=robot.inertia,
            )
        )
    return RunInfo(
        scenario_name=scenario.name,
        scenario_text=text,
        scenario_path=str(path),
        solver=loop.solver_name,
        solver_options=dict(loop.solver_options),
        dt=scenario.simulation.dt,
        steps=steps,
        robots=tuple(robots),
        versions=versions(),
    )
