"""What a run log records about its run before the first step (``RunInfo``)."""

from __future__ import annotations

import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from formcli import __version__
from formcli.loop.closed_loop import ClosedLoop
from formcli.records import Obstacle, RobotInfo, RunInfo
from formcli.scenario import Scenario
from formcli.solvers import registered_solvers

#: Packages whose versions can change a run's numbers or its log, stored in every log. The
#: solver's own package is added by ``run_info``.
VERSIONED_PACKAGES = (
    "formcli",
    "numpy",
    "scipy",
    "numba",
    "osqp",
    "qpsolvers",
    "pydantic",
    "mcap",
    "mcap-protobuf-support",
    "protobuf",
    "foxglove-schemas-protobuf",
)


def versions(extra: tuple[str, ...] = ()) -> dict[str, str]:
    """Python's and the main packages' versions (and ``extra`` packages'), for the log."""
    found = {"python": sys.version.split()[0]}
    for package in (*VERSIONED_PACKAGES, *extra):
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = __version__ if package == "formcli" else "not installed"
    return found


def run_info(scenario: Scenario, text: str, path: Path, loop: ClosedLoop, steps: int) -> RunInfo:
    """The log's header for ``loop`` running ``scenario`` (read from ``path`` as ``text``)."""
    robots = []
    followers = scenario.followers_by_name()
    for robot in scenario.robots:
        follower = followers.get(robot.name)
        robots.append(
            RobotInfo(
                name=robot.name,
                role="leader" if follower is None else "follower",
                leader=None if follower is None else follower.leader,
                mass=robot.mass,
                wheel_radius=robot.wheel_radius,
                half_axle=robot.half_axle,
                inertia=robot.inertia,
                radius=robot.radius,
                speed_limits=(float(robot.speed_limits[0]), float(robot.speed_limits[1])),
                turn_rate_limit=float(robot.turn_rate_limit),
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
        versions=versions(_solver_packages(loop)),
        tolerance=scenario.formation.tolerance.to_tolerance(),
        obstacles=tuple(Obstacle.from_json(o.model_dump()) for o in scenario.obstacles),
        log_layout=scenario.log.layout,
        scenario=scenario,
    )


def _solver_packages(loop: ClosedLoop) -> tuple[str, ...]:
    """The packages behind the loop's solver (and its fallback), from the solver registry."""
    entries = registered_solvers()
    names = [loop.solver_name]
    fallback = getattr(loop.on_failure, "fallback", None)
    if fallback:
        names.append(fallback)
    return tuple(
        sorted({entries[n].package for n in names if n in entries} - set(VERSIONED_PACKAGES))
    )
