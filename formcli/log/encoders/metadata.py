"""The ``formcli.run`` metadata record and what it needs from the scenario text."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from typing import Any

import yaml

from formcli.log.encoders import events, scene
from formcli.log.topics import LOG_EPOCH_KEY
from formcli.records import RobotInfo, RunInfo


def parse_scenario(info: RunInfo) -> Any:
    """The run's scenario model: the run's own (``info.scenario``), else parsed from its
    text; None when the text is not a valid scenario."""
    if info.scenario is not None:
        return info.scenario
    from formcli.scenario import Scenario  # imported here: the scenario module is heavier

    try:
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when available
        data = yaml.load(info.scenario_text, Loader=loader)  # noqa: S506 - a safe loader
        return Scenario.model_validate(data) if isinstance(data, dict) else None
    except Exception:  # any YAML or validation error: the scene simply has less in it
        return None


def torque_limits(scenario: Any) -> tuple[list[float], list[float]] | None:
    """``(min, max)`` wheel torque limits (N·m, right then left) of a scenario model, or None.

    Unbounded sides are ``-inf`` / ``inf``.
    """
    if scenario is None:
        return None
    lo, hi = scenario.mpc.torque_limits.arrays(2, "torque_limits")
    return [float(v) for v in lo], [float(v) for v in hi]


def _limits_json(limits: tuple[list[float], list[float]] | None) -> str:
    if limits is None:
        return "null"

    def side(values: list[float]) -> list[float | None]:
        return [v if math.isfinite(v) else None for v in values]

    return json.dumps({"min": side(limits[0]), "max": side(limits[1])})


def run_metadata(
    info: RunInfo, limits: tuple[list[float], list[float]] | None, epoch_ns: int = 0
) -> dict[str, str]:
    """String values of the ``formcli.run`` metadata record.

    ``torque_limits`` is JSON ``{"min": [right, left], "max": [right, left]}`` (N·m, ``null``
    for an unbounded side) or ``null`` when unknown; ``scene`` holds the scene constants;
    ``log_epoch_ns`` the log's epoch (ns since 1970-01-01 UTC, an integer); ``obstacles``
    the scenario's obstacles (JSON list, ``safety.Obstacle.to_json``); ``robots`` each
    robot's ``radius`` (m), ``speed_limits`` (m/s) and ``turn_rate_limit`` (rad/s) too;
    ``log_layout`` ``fleet`` only in a fleet log (absent: per robot).
    """
    names = [f.name for f in fields(RobotInfo)]
    robots = [{name: getattr(r, name) for name in names} for r in info.robots]  # (asdict
    # copies every field deeply: a second per 3,000 robots; their fields are plain values)
    constants = {
        "trail_period_s": scene.TRAIL_PERIOD,
        "trail_points": scene.TRAIL_POINTS,
        "link_error_scale_m": scene.LINK_ERROR_SCALE,
        "limit_tolerance_nm": events.LIMIT_TOLERANCE,
    }
    layout = {} if info.log_layout == "per_robot" else {"log_layout": str(info.log_layout)}
    return {
        **layout,
        "scenario_name": str(info.scenario_name),
        "scenario_path": str(info.scenario_path),
        "solver": str(info.solver),
        "solver_options": json.dumps(info.solver_options, sort_keys=True, default=str),
        "dt": repr(float(info.dt)),
        "planned_steps": str(int(info.steps)),
        "robots": json.dumps(robots),
        "torque_limits": _limits_json(limits),
        "scene": json.dumps(constants, sort_keys=True),
        "formation_tolerance": json.dumps(asdict(info.tolerance), sort_keys=True),
        "obstacles": json.dumps([o.to_json() for o in info.obstacles]),
        LOG_EPOCH_KEY: str(int(epoch_ns)),
    }
