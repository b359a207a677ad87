"""``formcli layout LOG_OR_SCENARIO``: a Foxglove (or Lichtblick) layout for a run's robots.

The layout has the panels of ``examples/foxglove-layout.json`` (which is this module's output
for ``scenarios/paper.yaml``; a test keeps the two the same): a 3D panel following the root
leader's frame, the paper's Figs. 3-6 (``/robots/NAME/state.tau_r``, ``.tau_l``, ``.omega``,
``.u``), the followers' formation distance error, the solver's iterations, residual and solve
time, and the ``/events`` log. Every plot has one series per robot (the formation error one
per follower), in the robots' order, each robot in the colour ``formcli plot`` gives it.

Settings chosen in the viewer (Lichtblick 1.10): plot lines of size 0.8 (the viewer draws a
darker dot of 1.2 x the line size at every sample that fits the panel, which at the default
size 1 turns dense series black), legends at the left of the data, and the 3D panel's
transform lines off (``scene.transforms.lineWidth: 0``) so that only the scene's own links
show, not a line from the world origin to every robot.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: matplotlib's ``tab10``: robot ``i`` has colour ``i % 10``, as in ``formcli plot``.
COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
LINE_SIZE = 0.8


@dataclass(frozen=True)
class LayoutRobot:
    """A robot as the layout needs it: its name and the robot it follows (None: the root)."""

    name: str
    leader: str | None


#: Plots of every robot: (panel id, title, topic suffix after ``/robots/NAME/``).
_ROBOT_PLOTS = (
    ("fig3_tau_r", "Fig. 3: right wheel torque tau_r (N·m)", "state.tau_r"),
    ("fig4_tau_l", "Fig. 4: left wheel torque tau_l (N·m)", "state.tau_l"),
    ("fig5_omega", "Fig. 5: angular speed omega (rad/s)", "state.omega"),
    ("fig6_u", "Fig. 6: linear speed u (m/s)", "state.u"),
)
_SOLVER_PLOTS = (
    ("solver_iterations", "Solver iterations (-)", "solver.iterations"),
    ("solver_residual", "Solver residual (solver units)", "solver.residual"),
    ("solver_time", "Solve time (ms)", "solver.solve_time_ms"),
)
_FORMATION_PLOT = ("formation_error", "Formation distance error (m)", "state.distance_error")


FLEET_PLOT_ROBOTS = 10
"""Robots plotted in a fleet log's layout (the first in the run's order; a plot of 10,000
series is unreadable): edit a series' index ``[i]`` in the viewer for another robot."""


def _series(index: int, robot: LayoutRobot, suffix: str, fleet: bool = False) -> dict[str, Any]:
    # in a fleet log every field is an array over the robots (formcli.log.encoders.fleet)
    field = suffix.split(".", 1)[1]
    path = f"/fleet.{field}[{index}]" if fleet else f"/robots/{robot.name}/{suffix}"
    return {
        "value": path,
        "enabled": True,
        "timestampMethod": "receiveTime",
        "label": robot.name,
        "color": COLOURS[index % len(COLOURS)],
        "lineSize": LINE_SIZE,
    }


def _plot(title: str, paths: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title,
        "title": title,
        "paths": paths,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "left",
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 140,
    }


def _three_d(root: str, fleet: bool = False) -> dict[str, Any]:
    if fleet:  # no per-robot frames (no /tf): the world, seen from above the start
        config = {
            **_three_d(root),
            "foxglovePanelTitle": "Fleet (/scene: every robot's heading segment)",
            "followMode": "follow-none",
            "topics": {"/scene": {"visible": True}, "/scene/static": {"visible": True}},
        }
        del config["followTf"]
        return config
    return {
        "foxglovePanelTitle": f"Formation (follows the {root})"
        if root == "leader"
        else f"Formation (follows {root})",
        "cameraState": {
            "perspective": True,
            "distance": 14,
            "phi": 40,
            "thetaOffset": -90,
            "target": [0, 0, 0],
            "targetOffset": [0, 0, 0],
            "targetOrientation": [0, 0, 0, 1],
            "fovy": 45,
            "near": 0.01,
            "far": 5000,
        },
        "followMode": "follow-position",
        "followTf": root,
        "scene": {
            "enableStats": False,
            "transforms": {"showLabel": False, "axisSize": 0.3, "lineWidth": 0},
        },
        "transforms": {},
        "topics": {
            "/scene": {"visible": True},
            "/scene/trails": {"visible": True},
            "/scene/static": {"visible": True},
        },
        "layers": {
            "grid": {
                "visible": True,
                "layerId": "foxglove.Grid",
                "frameId": "world",
                "size": 40,
                "divisions": 40,
                "lineWidth": 1,
                "color": "#248eff",
                "position": [10, 0, 0],
                "rotation": [0, 0, 0],
                "order": 1,
            }
        },
        "publish": {
            "type": "point",
            "poseTopic": "/move_base_simple/goal",
            "pointTopic": "/clicked_point",
            "poseEstimateTopic": "/initialpose",
            "poseEstimateXDeviation": 0.5,
            "poseEstimateYDeviation": 0.5,
            "poseEstimateThetaDeviation": 0.26179939,
        },
        "imageMode": {},
    }


def _split(direction: str, first: Any, second: Any, percentage: float) -> dict[str, Any]:
    return {
        "direction": direction,
        "first": first,
        "second": second,
        "splitPercentage": percentage,
    }


def layout(robots: list[LayoutRobot], fleet: bool = False) -> dict[str, Any]:
    """The layout of a run of ``robots`` (in the run's order), as JSON data; ``fleet``: of
    a fleet log (``log: {layout: fleet}``), its plots of the first ``FLEET_PLOT_ROBOTS``
    robots' entries of ``/fleet`` and a Raw Messages panel of ``/fleet`` in place of the
    events' log panel (events are still on ``/events``).

    Raises
    ------
    ValueError
        ``robots`` is empty or has no root (a robot without a leader).
    """
    roots = [r.name for r in robots if r.leader is None]
    if not roots:
        raise ValueError("the run has no root leader (every robot follows another)")
    indexed = list(enumerate(robots))
    shown = indexed[:FLEET_PLOT_ROBOTS] if fleet else indexed
    config: dict[str, Any] = {"3D!formation": _three_d(roots[0], fleet)}
    for key, title, suffix in _ROBOT_PLOTS:
        config[f"Plot!{key}"] = _plot(title, [_series(i, r, suffix, fleet) for i, r in shown])
    key, title, suffix = _FORMATION_PLOT
    followers = [_series(i, r, suffix, fleet) for i, r in indexed if r.leader is not None]
    config[f"Plot!{key}"] = _plot(title, followers[:FLEET_PLOT_ROBOTS] if fleet else followers)
    for key, title, suffix in _SOLVER_PLOTS:
        config[f"Plot!{key}"] = _plot(title, [_series(i, r, suffix, fleet) for i, r in shown])
    config["RosOut!events"] = {
        "foxglovePanelTitle": "Solver events (/events)",
        "searchTerms": [],
        "minLogLevel": 1,
        "topicToRender": "/events",
    }
    if fleet:
        del config["RosOut!events"]
        config["RawMessages!events"] = {
            "foxglovePanelTitle": "Every robot's record of the step (/fleet)",
            "topicPath": "/fleet",
            "diffEnabled": False,
            "diffMethod": "custom",
            "diffTopicPath": "",
            "showFullMessageForDiff": False,
            "fontSize": 12,
        }
    figures = _split(
        "row",
        _split("column", "Plot!fig3_tau_r", "Plot!fig4_tau_l", 50),
        _split("column", "Plot!fig5_omega", "Plot!fig6_u", 50),
        50,
    )
    solver = _split(
        "column",
        "Plot!solver_iterations",
        _split("column", "Plot!solver_residual", "Plot!solver_time", 50),
        33.3,
    )
    events = "RawMessages!events" if fleet else "RosOut!events"
    lower = _split("row", solver, _split("column", "Plot!formation_error", events, 40), 50)
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1},
        "layout": _split("row", "3D!formation", _split("column", figures, lower, 55), 38),
    }


def layout_text(robots: list[LayoutRobot], fleet: bool = False) -> str:
    """:func:`layout` as the text of a JSON file (indent 2, non-ASCII kept, a final newline)."""
    return json.dumps(layout(robots, fleet), indent=2, ensure_ascii=False) + "\n"


def robots_of(path: Path) -> tuple[str, list[LayoutRobot]]:
    """The scenario's name and robots of a run log (``.mcap``) or a scenario file.

    Raises
    ------
    UserError
        The scenario file is not valid (``formcli validate`` says why).
    LogError
        The log is not a formcli run log.
    """
    name, robots, _ = source_of(path)
    return name, robots


def source_of(path: Path) -> tuple[str, list[LayoutRobot], bool]:
    """:func:`robots_of`, and whether the run's log has the fleet layout (``log: {layout:
    fleet}``). Raises as :func:`robots_of`."""
    if path.suffix == ".mcap":
        from formcli.log.reader import read_log

        info = read_log(path).info
        robots = [LayoutRobot(r.name, r.leader) for r in info.robots]
        return info.scenario_name, robots, info.log_layout == "fleet"
    from formcli.scenario import read_scenario

    scenario = read_scenario(path).scenario
    leaders = {f.name: f.leader for f in scenario.formation.followers}
    robots = [LayoutRobot(r.name, leaders.get(r.name)) for r in scenario.robots]
    return scenario.name, robots, scenario.log.layout == "fleet"


def write_layout(path: Path, text: str, force: bool) -> None:
    """Write ``text`` to ``path`` through the one output module (:func:`formcli.log.files.
    write_output`): never through a link, an existing file replaced only with ``force``, a
    file another formcli process is writing refused, published whole or not at all.

    Raises
    ------
    OutputPathError
        ``path`` is a link, a directory, exists without ``force``, is being written by
        another formcli process, or its name is too long.
    OSError
        The file cannot be written.
    """
    from formcli.log.files import write_output

    write_output(path, text.encode("utf-8"), force, "--out", "layout")
