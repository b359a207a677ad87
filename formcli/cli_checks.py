"""Checks of command-line values that several commands share (``run``, ``compare``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .errors import UserError
from .wording import counted

if TYPE_CHECKING:  # (the scenario's models import pydantic and numba: not for every command)
    from .scenario import Simulation


def steps_to_run(steps: int | None, simulation: Simulation, scenario_path: Path) -> int:
    """The control steps a command runs: the scenario's, or ``--steps N`` within them.

    Raises
    ------
    UserError
        ``steps`` is beyond the scenario's duration (the message names the flag, the
        scenario's steps and the fix).
    """
    if steps is None:
        return simulation.steps
    if steps > simulation.steps:
        raise UserError(
            f"--steps {steps}: the scenario has {counted(simulation.steps, 'step')} "
            "(simulation.duration "
            f"{simulation.duration:g} s / dt {simulation.dt:g} s); use at most "
            f"{simulation.steps}, or lengthen simulation.duration in {scenario_path}"
        )
    return steps
