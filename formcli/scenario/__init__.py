"""Scenario files: YAML validated by Pydantic v2 models.

Units: metres, seconds, kilograms, newton-metres; angles in degrees in the file (``*_deg``
fields), radians inside the program. Unknown keys and non-finite numbers are errors; an
unbounded limit is written ``null``. ``formcli schema`` prints the JSON Schema (shipped as
``schema.json``, made from the models: :mod:`formcli.scenario.schema_file`).

Files are read with a safe YAML loader only (no tags that build Python objects, nothing is
evaluated), keeping the line and column of every key, so that each problem is reported as
``FILE:LINE:COLUMN: field.path: what is wrong (found ...)``, every problem of a file at once.

Rules beyond the field types (each error names the field it is about):

- robots: unique names; mass, wheel radius, half axle and inertia > 0; initial torques
  inside ``mpc.torque_limits``;
- formation: each follower is a robot, listed once, whose leader is another robot; no cycles;
  at least one robot, a root leader, follows nobody, and at most one root leader tracks
  ``leader_reference`` (the others have their own ``robots[].reference``; a follower has none);
- robots: ``speed_limits`` allow standing still (min <= 0 < max); a root leader's reference is
  no faster than its robot's top speed; no body starts overlapping an obstacle;
- obstacles: polygons convex, a wall's two points distinct;
- mpc: ``1 <= control_horizon <= horizon``; Q >= 0 and not all zero, R > 0; each limit has
  one value per input or output, every ``min`` below its ``max``; the increment limits allow a
  zero increment; ``soft_output_limits`` needs a finite output limit;
- simulation: ``dt`` and ``duration`` > 0, the duration a whole number of steps (at most
  10,000,000 steps); an unset ``mpc.horizon`` is 3 s of steps of ``dt``
  (``checks.default_horizon``), at least 3 steps (``dt`` <= 1.2 s), and a ``dt`` that leaves
  it fewer than 6 steps is a warning (``Scenario.warnings``);
- safety warnings (``safety_checks``): slots closer than their bodies, a formation too wide
  or too long for its waypoint path's corners, a root leader far from its path, an obstacle
  on a path (docs/SAFETY.md);
- leader_reference: finite poses over the whole run, horizon included. A ``waypoints`` path
  shorter than ``duration * speed`` is allowed: the reference stops at the last point and
  holds it, at the last segment's heading;
- solver: ``on_failure`` is ``abort`` (default), ``hold`` or ``{fallback: NAME, options:
  {...}, then: abort | hold}``. Whether the solvers are installed is checked when the file is
  used (:meth:`ScenarioFile.solver_problems`); with ``read_scenario(check_solvers=True)``, a
  file rejected for any problem also has its known solvers' options checked, so that an
  option a solver rejects is reported with the rest.

The ``mpc`` rules are field validators, not a check after the whole section: Pydantic skips
such a check when any field of the section fails, which would hide a problem behind another
(the ``simulation`` rule reads ``dt`` and ``duration`` only; the rules across sections run on
the raw data when the file is not valid).

The package, by concern: ``models`` (the Pydantic models and their field rules),
``trajectory`` (the leader's reference paths, and the strict types every model shares),
``checks`` (the rules across sections, on validated or raw inputs, and a command's
``--steps``), ``problem_size`` (QPs too large or too ill-conditioned to run), ``load``
(reading a file, every problem with its line and column, and the solver names and options it
asks for), ``yaml_positions`` (the safe YAML reader that keeps them), ``text_input`` (files
read with a bound), ``limits`` (every limit on the input, in one place) and ``schema_file``
(the models' JSON Schema, shipped as ``schema.json``).

May import: the model (in the methods that make its objects, and the size check's first
QP), the solvers, the compiled kernels, :mod:`formcli.records`, :mod:`formcli.verdict` and
:mod:`formcli.errors`; never the loop or anything above it (docs/ARCHITECTURE.md, "Layers").
"""

from typing import TYPE_CHECKING, Any

from formcli.scenario.limits import MAX_STEPS

if TYPE_CHECKING:
    from formcli.scenario.load import ScenarioFile, load_scenario, read_scenario, scenario_from_data
    from formcli.scenario.models import (
        MPC,
        FallbackPolicy,
        Follower,
        Formation,
        FormationTolerance,
        InitialState,
        Limits,
        Robot,
        Scenario,
        Simulation,
        SoftOutputLimits,
        SolverChoice,
        SolverOptions,
    )

# Every other name is imported on first use: the file reader (yaml, numpy) from `load`, the
# models (pydantic) from `models`. `formcli schema` prints the shipped schema.json
# (`schema_file`) and builds no model.
_LOAD = ("ScenarioFile", "load_scenario", "read_scenario", "scenario_from_data")

__all__ = [
    "MAX_STEPS",
    "MPC",
    "FallbackPolicy",
    "Follower",
    "Formation",
    "FormationTolerance",
    "InitialState",
    "Limits",
    "Robot",
    "Scenario",
    "ScenarioFile",
    "Simulation",
    "SoftOutputLimits",
    "SolverChoice",
    "SolverOptions",
    "load_scenario",
    "read_scenario",
    "scenario_from_data",
]


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module

    module = import_module(".load" if name in _LOAD else ".models", __name__)
    value = getattr(module, name)
    globals()[name] = value  # the next lookup is a plain attribute
    return value
