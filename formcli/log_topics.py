"""Names shared by the log's writers and readers: topics, metadata records, log times.

Topics of a run log (see :mod:`formcli.log_writer` for what each holds):
``/robots/<name>/state``, ``/robots/<name>/solver``, ``/tf``, ``/scene``, ``/scene/trails``,
``/scene/static`` and ``/events``.
"""

from __future__ import annotations

WORLD_FRAME = "world"
RUN_METADATA = "formcli.run"
VERSIONS_METADATA = "formcli.versions"
RESULT_METADATA = "formcli.result"
SCENARIO_ATTACHMENT = "scenario.yaml"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
TRAILS_TOPIC = "/scene/trails"
STATIC_SCENE_TOPIC = "/scene/static"
EVENTS_TOPIC = "/events"

SKIPPED = "skipped"
"""Solver status of a robot whose QP was not solved because an ``abort`` of a robot before it
stopped the step (its policy is ""). Such a record has no ``/events`` message and is left out
of the log summary's solver statistics (:func:`formcli.log_reader.summarize`)."""


def state_topic(name: str) -> str:
    """Topic of robot ``name``'s ``formcli.RobotStep`` messages."""
    return f"/robots/{name}/state"


def solver_topic(name: str) -> str:
    """Topic of robot ``name``'s ``formcli.SolverStep`` messages."""
    return f"/robots/{name}/solver"


def sim_ns(time: float) -> int:
    """Simulation time (s) to integer nanoseconds, ``round(time * 1e9)``."""
    return int(round(time * 1e9))
