"""Runs of the shipped scenarios, each made once per test session.

Several test modules judge the same file of ``scenarios/`` (the shipped-scenarios test, the
gallery, the safety gallery, the formations gallery): a full run of a gallery scenario takes
seconds, so each is run once and its records are shared. A run is judged as it is, never
changed: a test that needs another scenario makes its own. The two kinds of run are the two
ways a user drives the loop: the steps of ``ClosedLoop`` (no log) and ``formcli.run`` (the
``Run`` read back from its log).
"""

from __future__ import annotations

import functools

from paths import SCENARIOS

import formcli
from formcli.loop.closed_loop import ClosedLoop
from formcli.records import StepRecord
from formcli.scenario import Scenario, load_scenario

#: The shipped scenarios whose galleries judge them from their log (``shipped_run``); the
#: shipped-scenarios test reads these from the same run, the others from ``shipped_steps``.
LOGGED = frozenset(
    {
        "swap-wedge",
        "crossing-wedges",
        "column-obstacles",
        "wedge-moving-obstacle",
        "line-to-wedge",
        "trail-column8",
        "doorway",
    }
)


@functools.cache
def shipped_scenario(stem: str) -> Scenario:
    """``scenarios/STEM.yaml``, validated."""
    scenario, _ = load_scenario(SCENARIOS / f"{stem}.yaml")
    return scenario


@functools.cache
def shipped_steps(stem: str) -> tuple[StepRecord, ...]:
    """Every step of ``scenarios/STEM.yaml`` run in full by ``ClosedLoop``."""
    return tuple(ClosedLoop(shipped_scenario(stem)).run())


@functools.cache
def shipped_run(stem: str) -> formcli.Run:
    """``formcli.run("scenarios/STEM.yaml")``: the run read back from its log."""
    return formcli.run(SCENARIOS / f"{stem}.yaml")
