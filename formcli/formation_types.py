"""The formation's plain names, without numpy or numba: what the scenario's models need of
:mod:`formcli.formation` to be defined (``formcli schema`` builds them alone)."""

from __future__ import annotations

from typing import Literal

#: The axis a follower's angle ``Psi`` is measured from, in its leader's frame:
#: ``"lateral"`` its left axis, ``"heading"`` its heading (:mod:`formcli.formation`).
Convention = Literal["lateral", "heading"]
