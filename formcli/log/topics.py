"""Names shared by the log's writers and readers: topics, metadata records, log times.

Log times: a message's log (and publish) time is the log's epoch plus its scenario time,
``epoch_ns + round(t * 1e9)``. The epoch is in the ``formcli.run`` metadata
(``log_epoch_ns``; absent in logs written before it existed, meaning 0); every message also
carries its scenario time (``RobotStep.time``), so readers never need the epoch.

Topics of a run log (see :mod:`formcli.log.writer` for what each holds):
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

LOG_EPOCH_KEY = "log_epoch_ns"
"""Key of the ``formcli.run`` metadata holding the log's epoch (ns since 1970-01-01 UTC)."""

SKIPPED = "skipped"
"""Solver status of a robot whose QP was not solved because an ``abort`` of a robot before it
stopped the step (its policy is ""). Such a record has no ``/events`` message and is left out
of the log summary's solver statistics (:func:`formcli.log.reader.summarize`)."""


def state_topic(name: str) -> str:
    """Topic of robot ``name``'s ``formcli.RobotStep`` messages."""
    return f"/robots/{name}/state"


def solver_topic(name: str) -> str:
    """Topic of robot ``name``'s ``formcli.SolverStep`` messages."""
    return f"/robots/{name}/solver"


def sim_ns(time: float) -> int:
    """Simulation time (s) to integer nanoseconds, ``round(time * 1e9)``."""
    return int(round(time * 1e9))


def log_epoch_ns(run_metadata: dict[str, str]) -> int:
    """The epoch (ns) of a log from its ``formcli.run`` metadata; 0 when absent or unreadable
    (logs written before the epoch existed start at 0)."""
    try:
        return max(0, int(run_metadata.get(LOG_EPOCH_KEY, "0")))
    except (TypeError, ValueError):
        return 0
