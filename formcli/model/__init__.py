"""The robot model and its predictive controller's QP: :mod:`.rollout` (the robot's equations,
compiled, and the rollout that builds every robot's prediction), :mod:`.robot` (its
parameters, a step for Python use), :mod:`.formation` (the formation's geometry: a follower's
slot behind its leader, the measured distance and angle) and :mod:`.mpc` (the QP of one
control step, for one robot or all of them).

May import: :mod:`formcli.records`, :mod:`formcli.errors`, :mod:`formcli.compiled` and
:mod:`formcli.solvers`; never the scenario (whose models make this folder's objects: the
scenario sits above it). The package itself holds the formation's plain names, without numpy
or numba, that the scenario's models need to be defined (``formcli schema`` builds them
alone).
"""

from __future__ import annotations

from typing import Literal

#: The axis a follower's angle ``Psi`` is measured from, in its leader's frame:
#: ``"lateral"`` its left axis, ``"heading"`` its heading (:mod:`formcli.model.formation`).
Convention = Literal["lateral", "heading"]
