"""The configuration shared by every model of a scenario file: strict types.

Pydantic's lax mode would read ``mass: "2"`` as 2.0 kg, ``mpc.control_horizon: true`` as 1
and ``mass: true`` as 1.0: a scenario's numbers must be numbers and its booleans booleans.
Strict mode does that (an integer is still a valid float), but it also wants a tuple where
YAML can only give a list: the tuple fields are therefore :data:`Pair`, :data:`Triple` and
:data:`Quintuple`, lax for the container, strict for the numbers inside.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import ConfigDict, Strict

SCENARIO_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, strict=True)
"""Unknown keys, non-finite numbers and values of another type are errors."""

Pair = Annotated[tuple[float, float], Strict(False)]
"""Two numbers, written as a YAML list."""

Triple = Annotated[tuple[float, float, float], Strict(False)]
"""Three numbers, written as a YAML list."""

Quintuple = Annotated[tuple[float, float, float, float, float], Strict(False)]
"""Five numbers, written as a YAML list."""
