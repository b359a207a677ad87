"""Reading a scenario file: safe YAML with key positions, every problem of the file at once.

Files are read with a safe YAML loader only (no tags that build Python objects, nothing is
evaluated), keeping the line and column of every key, so that each problem is reported as
``FILE:LINE:COLUMN: field.path: what is wrong (found ...)``. Pydantic skips a model's own
checks when one of its fields fails, so the file is validated again without its unknown keys,
and each rule across sections (``checks``) runs on the parts of the raw data it reads that
are valid on their own. Solver names are checked against the registry here; the options of
the file's solvers are checked (``formcli.solvers.registry.check_solver``) when the file is
rejected anyway, so that they are reported with the rest.
"""

from __future__ import annotations

import copy
import functools
import gc
import types
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import numpy as np
import yaml
from pydantic import BaseModel, Field, TypeAdapter, ValidationError

from formcli.errors import NAME_PATTERN, Problem, ScenarioError, problems_from_validation
from formcli.scenario import yaml_positions
from formcli.scenario.checks import (
    Issue,
    Loc,
    _raise,
    default_horizon,
    graph_issues,
    horizon_issues,
    obstacle_issues,
    problem_issues,
    reference_issues,
    root_reference_issues,
    run_length_issues,
    torque_issues,
)
from formcli.scenario.limits import MAX_DEPTH, MAX_ROBOTS
from formcli.scenario.models import (
    MPC,
    Follower,
    Horizon,
    Limits,
    Robot,
    Safety,
    Scenario,
    Simulation,
    SolverOptions,
)
from formcli.scenario.obstacles import Obstacle
from formcli.scenario.text_input import InputFileError, read_text
from formcli.scenario.trajectory import LeaderReference


class _Unusable(Exception):
    """The raw data a rule reads is not valid on its own."""


_ADAPTERS: dict[Any, TypeAdapter] = {}


def _valid(annotation: Any, value: Any) -> Any:
    if annotation not in _ADAPTERS:
        _ADAPTERS[annotation] = TypeAdapter(annotation)
    try:
        return _ADAPTERS[annotation].validate_python(value)
    except ValidationError:
        raise _Unusable from None


def _raw(data: Any, *path: Hashable, default: Any = None) -> Any:
    for part in path:
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, dict):
            return default
        else:
            raise _Unusable
    return data


_Name = Annotated[str, Field(min_length=1, pattern=NAME_PATTERN)]
_Finite = Annotated[float, Field(allow_inf_nan=False)]
_Torque = tuple[_Finite, _Finite]


def _raw_robots(data: Any) -> list:
    robots = _raw(data, "robots")
    if not isinstance(robots, list) or not all(isinstance(r, dict) for r in robots):
        raise _Unusable
    return robots


def _graph_inputs_from_data(data: Any) -> tuple:
    robots = _raw_robots(data)
    names = [_valid(_Name, r.get("name")) for r in robots]
    followers = _valid(list[Follower], _raw(data, "formation", "followers", default=[]))
    return names, followers, [r.get("reference") is not None for r in robots]


def _root_reference_inputs_from_data(data: Any) -> tuple:
    robots = _valid(list[Robot], _raw(data, "robots"))
    followers = _valid(list[Follower], _raw(data, "formation", "followers", default=[]))
    reference = _valid(LeaderReference, _raw(data, "leader_reference", default={}))
    simulation = _valid(Simulation, _raw(data, "simulation", default={}))
    return robots, followers, reference, simulation


def _obstacle_inputs_from_data(data: Any) -> tuple:
    robots = _valid(list[Robot], _raw(data, "robots"))
    return robots, _valid(list[Obstacle], _raw(data, "obstacles", default=[]))


def _torque_inputs_from_data(data: Any) -> tuple:
    torques = [_valid(_Torque, r.get("initial_torque", (0.0, 0.0))) for r in _raw_robots(data)]
    limits = _raw(data, "mpc", "torque_limits", default=MPC.model_fields["torque_limits"].default)
    return torques, _valid(Limits, limits)


def _horizon_inputs_from_data(data: Any) -> tuple:
    horizon = _valid(Horizon | None, _raw(data, "mpc", "horizon"))
    control_horizon = _valid(Horizon | None, _raw(data, "mpc", "control_horizon"))
    simulation = _valid(Simulation, _raw(data, "simulation", default={}))
    return horizon, control_horizon, simulation.dt


def _run_length_inputs_from_data(data: Any) -> tuple:
    horizon = _valid(Horizon | None, _raw(data, "mpc", "horizon"))
    return horizon, _valid(Simulation, _raw(data, "simulation", default={}))


def _reference_inputs_from_data(data: Any) -> tuple:
    reference = _valid(LeaderReference, _raw(data, "leader_reference", default={}))
    simulation = _valid(Simulation, _raw(data, "simulation", default={}))
    horizon = _valid(Horizon | None, _raw(data, "mpc", "horizon"))
    return reference, simulation, horizon or default_horizon(simulation.dt)


@dataclass(frozen=True)
class _Rule:
    """A rule across sections (``checks``): ``check(*inputs)``, its inputs read from the raw
    data of a file that is not valid as a whole (``_Unusable`` when the parts it reads are
    not valid either; ``models.Scenario`` runs the same checks on a valid scenario)."""

    check: Callable[..., list[Issue]]
    from_data: Callable[[Any], tuple]


def _problem_inputs_from_data(data: Any) -> tuple:
    robots = _valid(list[Robot], _raw(data, "robots"))
    mpc = _valid(MPC, _raw(data, "mpc", default={}))
    simulation = _valid(Simulation, _raw(data, "simulation", default={}))
    if horizon_issues(mpc.horizon, mpc.control_horizon, simulation.dt) or run_length_issues(
        mpc.horizon, simulation
    ):
        raise _Unusable  # no horizon to size the QPs with (the horizon's rule reports it)
    safety = _valid(Safety, _raw(data, "safety", default={}))
    obstacles = _valid(list[Obstacle], _raw(data, "obstacles", default=[]))
    return robots, mpc.at_dt(simulation.dt), simulation.dt, safety, len(obstacles)


_CROSS_RULES = (
    _Rule(graph_issues, _graph_inputs_from_data),
    _Rule(torque_issues, _torque_inputs_from_data),
    _Rule(horizon_issues, _horizon_inputs_from_data),
    _Rule(run_length_issues, _run_length_inputs_from_data),
    _Rule(reference_issues, _reference_inputs_from_data),
    _Rule(problem_issues, _problem_inputs_from_data),
    _Rule(root_reference_issues, _root_reference_inputs_from_data),
    _Rule(obstacle_issues, _obstacle_inputs_from_data),
)


@dataclass(frozen=True)
class ScenarioFile:
    """A scenario file read and validated, with the positions of its keys.

    Attributes
    ----------
    path : Path
    text : str
        The file's text, as read.
    scenario : Scenario
    located : yaml_positions.Located
        The parsed document with the line and column of every key.
    """

    path: Path
    text: str
    scenario: Scenario
    located: yaml_positions.Located

    def problem(self, loc: Sequence[Hashable], message: str) -> Problem:
        """A problem about the field at ``loc`` (a path in the file), located in the file."""
        loc = tuple(loc)
        position = self.located.position(loc)
        return Problem(
            message,
            ".".join(str(p) for p in loc),
            None if position is None else position.line,
            None if position is None else position.column,
        )

    def error(self, loc: Sequence[Hashable], message: str) -> ScenarioError:
        """A ``ScenarioError`` with one problem about the field at ``loc``."""
        return ScenarioError(self.path, [self.problem(loc, message)])

    def warnings(self) -> list[Problem]:
        """Doubtful settings that are not errors (``Scenario.warnings``), located in the file;
        ``formcli validate`` and ``run`` print each as a ``warning:`` line."""
        return [self.problem(loc, message) for loc, message in self.scenario.warnings()]

    def solver_problems(self, override: str | None = None) -> list[Problem]:
        """Solver names of the file that no installed solver has (built in or entry point).

        ``override`` replaces ``solver.name`` (the ``--solver`` option); it is not a key of
        the file and is not checked here.
        """
        return _solver_name_problems(self.located, override)


def _solver_name_problems(located: yaml_positions.Located, override: str | None) -> list[Problem]:
    """Unknown solver names at ``solver.name`` and ``solver.on_failure.fallback`` (raw data)."""
    from formcli.solvers import registered_solvers

    known = registered_solvers()
    listing = ", ".join(sorted(known))
    solver = located.data.get("solver") if isinstance(located.data, dict) else None
    if not isinstance(solver, dict):
        return []
    policy = solver.get("on_failure")
    names = [] if override is not None else [(("solver", "name"), solver.get("name", "sdn"))]
    if isinstance(policy, dict):
        names.append((("solver", "on_failure", "fallback"), policy.get("fallback")))
    problems = []
    for loc, name in names:
        if isinstance(name, str) and name and name not in known:
            position = located.position(loc)
            problems.append(
                Problem(
                    f"unknown solver '{name}'; registered solvers: {listing}",
                    ".".join(loc),
                    None if position is None else position.line,
                    None if position is None else position.column,
                )
            )
    return problems


def _solver_option_problems(located: yaml_positions.Located, override: str | None) -> list[Problem]:
    """Options that the file's known solvers reject (``solver.options`` and
    ``solver.on_failure.options``, from the raw data), or that make them fail at a first
    solve; solvers the file names that cannot be loaded here are reported at their name.

    Makes each named solver and solves a one-variable QP with it, so it is only called for a
    file that is rejected anyway: a valid file's solvers are checked when the run sets them up.
    """
    from formcli.errors import SolverSetupError
    from formcli.solvers import registered_solvers
    from formcli.solvers.registry import check_solver

    solver = located.data.get("solver") if isinstance(located.data, dict) else None
    if not isinstance(solver, dict):
        return []
    checks: list[tuple[Any, Any, Loc, Loc]] = []
    if override is None:
        name = solver.get("name", "sdn")
        checks.append((name, solver.get("options", {}), ("solver", "name"), ("solver", "options")))
    policy = solver.get("on_failure")
    if isinstance(policy, dict):
        where = ("solver", "on_failure")
        name, options = policy.get("fallback"), policy.get("options", {})
        checks.append((name, options, (*where, "fallback"), (*where, "options")))
    known = registered_solvers()
    problems = []
    for name, options, name_loc, options_loc in checks:
        if not isinstance(name, str) or name not in known:
            continue  # an unknown name is reported by _solver_name_problems
        try:
            valid = _valid(SolverOptions, options)
        except _Unusable:
            continue  # reported by the validation
        try:
            check_solver(name, dict(valid), name_loc, options_loc)
        except SolverSetupError as exc:
            loc = name_loc if exc.loc is None else exc.loc
            position = located.position(loc)
            problems.append(
                Problem(
                    exc.message,
                    ".".join(str(p) for p in loc),
                    None if position is None else position.line,
                    None if position is None else position.column,
                )
            )
    return problems


def _gc_paused(read: Callable[..., ScenarioFile]) -> Callable[..., ScenarioFile]:
    """``read`` with Python's cyclic garbage collector paused: reading a file builds
    hundreds of thousands of objects (nodes, positions, models), none of them garbage in a
    cycle, and each full collection walks them all again, which made a 10,000-robot file
    take twice as long to read as linear growth from 1,000 would (5.5 s against 2.9 s)."""

    @functools.wraps(read)
    def paused(*args: Any, **kwargs: Any) -> ScenarioFile:
        if not gc.isenabled():
            return read(*args, **kwargs)
        gc.disable()
        try:
            return read(*args, **kwargs)
        finally:
            gc.enable()

    return paused


@_gc_paused
def read_scenario(
    path: str | Path, check_solvers: bool = False, solver_override: str | None = None
) -> ScenarioFile:
    """Read and validate a scenario file, keeping the positions of its keys.

    Parameters
    ----------
    path : str or Path
    check_solvers : bool
        Also report solver names (``solver.name``, ``solver.on_failure.fallback``) that no
        installed solver has, with the other problems of the file; when the file has any
        problem, also the options its known solvers reject (``solver.options``,
        ``solver.on_failure.options``), so that no problem hides another.
    solver_override : str, optional
        The solver that replaces ``solver.name`` (``--solver``): its name is then not checked.

    Raises
    ------
    ScenarioError
        The file is missing, not YAML, or fails validation (every problem of the file, each
        with its line and column).
    """
    path = Path(path)
    try:
        text = read_text(path)
    except FileNotFoundError:
        raise ScenarioError(path, ["the file does not exist; check the path"]) from None
    except InputFileError as exc:
        raise ScenarioError(path, [str(exc)]) from None
    try:
        located = yaml_positions.load(text)
    except (yaml_positions.YAMLSyntaxError, yaml_positions.TooLargeError) as exc:
        line = None if exc.position is None else exc.position.line
        column = None if exc.position is None else exc.position.column
        prefix = "is not valid YAML: " if isinstance(exc, yaml_positions.YAMLSyntaxError) else ""
        raise ScenarioError(path, [Problem(prefix + exc.message, "", line, column)]) from None
    return _checked(path, text, located, check_solvers, solver_override)


@_gc_paused
def scenario_from_data(
    data: Mapping[str, Any],
    name: str = "<dict>",
    check_solvers: bool = False,
    solver_override: str | None = None,
) -> ScenarioFile:
    """Validate a scenario given as Python data (what a scenario file's YAML reads as).

    The data goes through the very checks of :func:`read_scenario`, and its problems are
    reported the same way, by field path but without a line and column:
    ``<dict>: mpc.horizon: ...``. Tuples and numpy arrays and scalars are taken as lists and
    numbers.

    Parameters
    ----------
    data : mapping
        The scenario's sections, as in a file (``{"robots": [{"name": "leader"}], ...}``).
    name : str
        What the error messages and ``ScenarioFile.path`` call the data.
    check_solvers, solver_override
        As for :func:`read_scenario`.

    Returns
    -------
    ScenarioFile
        Its ``text`` is the data written as YAML (what a log attaches as ``scenario.yaml``).

    Raises
    ------
    ScenarioError
        Every problem of the data.
    """
    path = Path(name)
    try:
        plain = _plain(data)
    except _NotATree as exc:
        raise ScenarioError(path, [Problem(exc.message, ".".join(map(str, exc.where)))]) from None
    try:
        text = yaml.dump(
            plain, Dumper=yaml_positions.SafeDumper, sort_keys=False, allow_unicode=True
        )
    except yaml.YAMLError as exc:
        raise ScenarioError(path, [f"holds a value that is not plain data ({exc})"]) from None
    located = yaml_positions.load(text)
    # The field paths stay (error locations are resolved through them); the positions are
    # those of the text written here, which the user never saw, so they are dropped.
    located = located.without_positions()
    return _checked(path, text, located, check_solvers, solver_override)


class _NotATree(Exception):
    """Data that holds itself, or nests deeper than a scenario file may."""

    def __init__(self, message: str, where: tuple) -> None:
        super().__init__(message)
        self.message = message
        self.where = where


def _plain(value: Any, where: tuple = (), inside: frozenset = frozenset()) -> Any:
    """``value`` with mappings as dicts, sequences as lists and numpy scalars as numbers.

    Raises
    ------
    _NotATree
        A mapping or list that holds itself (a cycle, at ``where``), or nesting deeper than
        ``MAX_DEPTH`` (what a scenario file may nest).
    """
    if isinstance(value, Mapping | list | tuple | np.ndarray):
        if id(value) in inside:
            raise _NotATree("holds itself (a cycle): scenario data must be a tree", where)
        if len(where) >= MAX_DEPTH:
            raise _NotATree(f"nests deeper than {MAX_DEPTH} levels", where)
        inside = inside | {id(value)}
    if isinstance(value, Mapping):
        return {k: _plain(v, (*where, k), inside) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v, (*where, i), inside) for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _checked(
    path: Path,
    text: str,
    located: yaml_positions.Located,
    check_solvers: bool,
    solver_override: str | None,
) -> ScenarioFile:
    """Every problem of a parsed scenario at once (``ScenarioError``), or the valid file."""
    data = located.data
    if not isinstance(data, dict):
        raise ScenarioError(
            path,
            [
                Problem(
                    "must be a YAML mapping with keys such as robots, mpc (found "
                    f"{'an empty file' if data is None else type(data).__name__})",
                    "",
                    1,
                    1,
                )
            ],
        )
    robots = data.get("robots")
    if isinstance(robots, list) and len(robots) > MAX_ROBOTS:
        # alone: every rule across the robots would run on a fleet too large, and say so
        # once per robot (82 s and 10,001 problems at one robot past the limit)
        position = located.position(("robots",))
        raise ScenarioError(
            path,
            [
                Problem(
                    f"lists {len(robots):,} robots, more than the {MAX_ROBOTS:,} formcli runs "
                    "in one scenario (the memory and time of a step grow with the robots: "
                    "docs/PERFORMANCE.md); split the fleet into several scenarios",
                    "robots",
                    None if position is None else position.line,
                    None if position is None else position.column,
                )
            ],
        )
    problems = [
        Problem(
            f"duplicate key (first at line {d.first.line}); YAML would keep only the last one",
            ".".join(str(p) for p in d.path),
            d.again.line,
            d.again.column,
        )
        for d in located.duplicates
    ]
    scenario, invalid = _validated(data, located)
    problems += invalid
    if check_solvers:
        problems += _solver_name_problems(located, solver_override)
        if problems:  # rejected anyway: the options of its known solvers go with the rest
            problems += _solver_option_problems(located, solver_override)
    if problems:
        raise ScenarioError(path, problems)
    if scenario is None:  # (never: a failed validation has problems; raises as it did)
        scenario = Scenario.model_validate(data)
    return ScenarioFile(path, text, scenario, located)


def load_scenario(path: str | Path) -> tuple[Scenario, str]:
    """Read and validate a scenario file; returns the model and the file's text.

    Raises
    ------
    ScenarioError
        The file is missing, not YAML, or fails validation (every error of the file).
    """
    file = read_scenario(path)
    return file.scenario, file.text


def _validated(
    data: dict, located: yaml_positions.Located
) -> tuple[Scenario | None, list[Problem]]:
    """The scenario of ``data`` and no problem, or None and every problem Pydantic and the
    rules find in it (validated once: the rules build each robot's first QP).

    Pydantic skips a model's own checks when one of its fields fails, so two more passes
    keep a file's problems together: the data is validated again without its unknown keys
    (so that an unknown key does not hide the checks of its section), and each rule across
    sections runs on whatever parts of the raw data it reads that are valid on their own.
    """
    known = _known_keys(data)
    try:
        return Scenario.model_validate(data), []
    except ValidationError as exc:
        first = exc
    problems = problems_from_validation(first, located, known)
    extra = [e for e in first.errors() if e["type"] == "extra_forbidden"]
    if extra:
        stripped = copy.deepcopy(data)
        for err in extra:
            _delete(stripped, located.resolve(err["loc"])[0])
        try:
            Scenario.model_validate(stripped)
        except ValidationError as again:
            problems += [
                p
                for p in problems_from_validation(again, located, known)
                if p.location and not p.message.startswith("unknown key")
            ]
    else:
        stripped = data
    issues: list[Issue] = []
    for rule in _CROSS_RULES:
        try:
            inputs = rule.from_data(stripped)
        except _Unusable:
            continue
        issues += rule.check(*inputs)
    try:
        _raise("Scenario", issues)
    except ValidationError as rules:
        problems += problems_from_validation(rules, located, known)
    unique: dict[tuple, Problem] = {}
    for p in problems:
        unique.setdefault((p.location, p.message), p)
    return None, list(unique.values())


def _delete(data: Any, path: Loc) -> None:
    for part in path[:-1]:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return
    if isinstance(data, dict):
        data.pop(path[-1], None)


# ------------------------------------------------------------------ keys of the schema


def _known_keys(data: Any) -> Callable[[Loc], list[str] | None]:
    """``keys(path)``: the keys allowed in the mapping at ``path`` of the file ``data``."""

    def keys(path: Loc) -> list[str] | None:
        annotation: Any = Scenario
        value = data
        for part in path:
            if isinstance(part, int):
                annotation = _element(annotation)
            else:
                model = _model_of(annotation, value)
                if model is None or part not in model.model_fields:
                    return None
                annotation = model.model_fields[part].annotation
            try:
                value = value[part]
            except (KeyError, IndexError, TypeError):
                value = None
        model = _model_of(annotation, value)
        return None if model is None else list(model.model_fields)

    return keys


def _element(annotation: Any) -> Any:
    origin = get_origin(annotation)
    if origin is Annotated:
        return _element(get_args(annotation)[0])
    if origin in (list, tuple):
        return get_args(annotation)[0]
    if origin in (Union, types.UnionType):
        for member in get_args(annotation):
            element = _element(member)
            if element is not None:
                return element
    return None


def _model_of(annotation: Any, value: Any) -> type[BaseModel] | None:
    origin = get_origin(annotation)
    if origin is Annotated:
        return _model_of(get_args(annotation)[0], value)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if origin in (Union, types.UnionType):
        models = [m for a in get_args(annotation) if (m := _model_of(a, value)) is not None]
        if len(models) == 1:
            return models[0]
        kind = value.get("type") if isinstance(value, dict) else None
        for model in models:
            field = model.model_fields.get("type")
            if field is not None and field.default == kind:
                return model
    return None
