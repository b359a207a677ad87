"""Sweep files: YAML validated by Pydantic, expanded into cases, every case validated.

A sweep file names a base scenario (relative to the sweep file), a ``grid`` (every
combination of its values, the last path varying fastest) and optional ``samples`` (``n``
random draws from a ``seed``, crossed with the grid or added after it)::

    scenario: paper.yaml
    grid:
      robots.follower1.initial_state.x: [-2.0, -1.4, -0.8]
      mpc.horizon: [20, 40]
    samples:
      n: 200
      seed: 7
      combine: cross          # cross (default): every grid point with each draw; add: after
      params:
        robots.follower2.initial_state.y: {uniform: [-2.6, -1.4]}
        noise.position_m: {choice: [0.0, 0.01, 0.05]}
    seed: 100                 # optional: case i's perturbation seeds are 100 + i

Keys are dotted paths (:mod:`formcli.sweep.paths`). Every case is built and validated before
anything runs (:func:`read_sweep`); a problem of the file is reported as
``FILE:LINE:COLUMN: field: what is wrong``, an invalid case by its number, its values and the
problem, located at the key of the value that the problem is about when it is one of them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Strict,
    ValidationError,
    model_validator,
)

from formcli.errors import (
    Problem,
    ScenarioError,
    SolverSetupError,
    UserError,
    counted,
    problems_from_validation,
)
from formcli.scenario import Scenario, read_scenario, yaml_positions
from formcli.scenario.limits import MAX_SEED
from formcli.scenario.text_input import InputFileError, read_text
from formcli.scenario.trajectory import SCENARIO_CONFIG
from formcli.sweep import paths

MAX_CASES = 1_000_000
"""Most cases a sweep may expand to."""

PERTURBATION_SEEDS = ("noise.seed", "disturbance.seed")
"""The scenario fields that a sweep's ``seed`` sets, case by case (unless varied)."""

_SHOWN_CASES = 5  # invalid cases listed in full in an error


class _Model(BaseModel):
    # strict as the scenario's models: `n: "5"` or `randint: ["1", "5"]` are errors, not 5
    model_config = SCENARIO_CONFIG


Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
"""A random seed: a 64-bit integer (the results' and the log's type)."""


class Draw(_Model):
    """One random distribution; exactly one key."""

    uniform: Annotated[tuple[float, float], Strict(False)] | None = None  # [low, high)
    # log-uniform on [low, high)
    loguniform: Annotated[tuple[PositiveFloat, PositiveFloat], Strict(False)] | None = None
    # [mean, standard deviation]
    normal: Annotated[tuple[float, NonNegativeFloat], Strict(False)] | None = None
    # integers in [low, high], both included
    randint: Annotated[tuple[int, int], Strict(False)] | None = None
    choice: Annotated[list[Any], Field(min_length=1)] | None = None  # equally likely values

    @model_validator(mode="after")
    def _one(self) -> Draw:
        given = [k for k in type(self).model_fields if getattr(self, k) is not None]
        if len(given) != 1:
            kinds = ", ".join(type(self).model_fields)
            raise ValueError(f"give exactly one distribution of: {kinds} (found {len(given)})")
        for kind in ("uniform", "loguniform", "randint"):
            bounds = getattr(self, kind)
            if bounds is not None and not bounds[0] < bounds[1]:
                raise ValueError(f"{kind}: the low bound must be below the high bound")
        if self.uniform is not None and not math.isfinite(self.uniform[1] - self.uniform[0]):
            raise ValueError(
                "uniform: high - low is beyond double precision; give bounds less than "
                "about 1e308 apart"
            )
        if self.randint is not None and not -(2**63) <= self.randint[0] <= self.randint[1] < 2**63:
            raise ValueError("randint: the bounds must be 64-bit integers (below 2**63 in size)")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in type(self).model_fields if getattr(self, k) is not None)

    def draw(self, rng: np.random.Generator, n: int) -> list[Any]:
        """``n`` values (Python numbers, or the choice's own values)."""
        if self.uniform is not None:
            return rng.uniform(*self.uniform, n).tolist()
        if self.loguniform is not None:
            low, high = np.log(self.loguniform)
            return np.exp(rng.uniform(low, high, n)).tolist()
        if self.normal is not None:
            return rng.normal(*self.normal, n).tolist()
        if self.randint is not None:
            return rng.integers(self.randint[0], self.randint[1], n, endpoint=True).tolist()
        assert self.choice is not None
        return [self.choice[i] for i in rng.integers(0, len(self.choice), n)]


class Samples(_Model):
    """``n`` random cases drawn from ``seed``, one value per parameter and case."""

    n: PositiveInt
    seed: Seed = 0
    combine: Literal["cross", "add"] = "cross"
    params: Annotated[dict[str, Draw], Field(min_length=1)]


class SweepSpec(_Model):
    """A sweep file."""

    scenario: str = Field(min_length=1)  # the base scenario, relative to the sweep file
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    samples: Samples | None = None
    seed: Seed | None = None  # case i's perturbation seeds are seed + i

    @model_validator(mode="after")
    def _something(self) -> SweepSpec:
        if not self.grid and self.samples is None:
            raise ValueError("varies nothing: give a grid, samples, or both")
        both = set(self.grid) & set(self.samples.params if self.samples else {})
        if both:
            raise ValueError(f"{', '.join(sorted(both))}: varied in both grid and samples")
        return self


@dataclass(frozen=True)
class Case:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Case number, from 0 (``DIR/logs/case-NNNN.mcap``).
    values : dict
        The value of each varied path that this case sets (a sample case added after the
        grid sets no grid path).
    """

    index: int
    values: dict[str, Any]


@dataclass
class Sweep:
    """A sweep file read, with its base scenario and every case (each one validated).

    Attributes
    ----------
    path : Path
        The sweep file.
    text : str
        Its text, as read (stored as ``DIR/sweep.yaml``).
    spec : SweepSpec
    base_path : Path
        The base scenario file.
    base : dict
        The base scenario's raw data.
    varied : list[str]
        The varied paths, grid first then samples, in file order: one results column each.
    cases : list[Case]
    """

    path: Path
    text: str
    spec: SweepSpec
    base_path: Path
    base: dict
    varied: list[str]
    cases: list[Case]

    def case_seed(self, case: Case) -> int | None:
        """The case's ``noise.seed``: ``seed + index`` when the sweep has a seed (and does
        not vary ``noise.seed`` itself), else the scenario's; None when it sets none."""
        value = paths.get_path(self.case_data(case), "noise.seed")
        return None if value is paths.MISSING or value is None else int(value)

    def case_data(self, case: Case) -> dict:
        """The raw scenario data of ``case``: the base with its values (and seeds) set."""
        values: dict[str, Any] = {}
        if self.spec.seed is not None:
            for path in PERTURBATION_SEEDS:
                if path not in case.values:
                    values[path] = self.spec.seed + case.index
        values.update(case.values)
        data = paths.with_values(self.base, values)
        name = data.get("name", "scenario")
        data["name"] = f"{name}-case-{case.index:04d}"
        return data

    def case_text(self, case: Case) -> str:
        """The YAML text of ``case``'s scenario (what its log attaches)."""
        return case_yaml(self, case)

    def column_value(self, case: Case, path: str) -> Any:
        """What the results column of ``path`` holds for ``case``: its value in the case's
        scenario (the base's for a path the case does not set; None if absent)."""
        if path in case.values:
            return case.values[path]
        value = paths.get_path(self.base, path)
        return None if value is paths.MISSING else value

    def digest(self) -> str:
        """A fingerprint of every case's scenario (``--resume`` checks it)."""
        h = hashlib.sha256()
        h.update(json.dumps(self.base, sort_keys=True, default=str).encode())
        for case in self.cases:
            h.update(json.dumps([case.index, case.values], sort_keys=True, default=str).encode())
        h.update(str(self.spec.seed).encode())
        return h.hexdigest()


def case_yaml(sweep: Sweep, case: Case) -> str:
    header = f"# case {case.index} of sweep {sweep.path.name}: {describe(case.values)}\n"
    from formcli.sweep.case import dump_yaml

    return header + dump_yaml(sweep.case_data(case))


def describe(values: Mapping[str, Any]) -> str:
    """``path = value, ...`` of a case, for messages."""
    if not values:
        return "the base scenario"
    return ", ".join(f"{p} = {_show(v)}" for p, v in values.items())


def _show(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return json.dumps(value) if not isinstance(value, str) else value


class SweepError(ScenarioError):
    """A sweep file that cannot be run (every problem of the file, or its invalid cases);
    ``note`` ends the message."""

    def __init__(self, path: Path | str, problems: list, note: str = "") -> None:
        self.note = note
        super().__init__(path, problems)

    def lines(self) -> list[str]:
        return super().lines() + ([f"  {self.note}"] if self.note else [])


def read_sweep(path: str | Path, check_solvers: bool = True) -> Sweep:
    """Read a sweep file, its base scenario, and build and validate every case.

    Raises
    ------
    UserError
        ``SweepError`` for a problem of the sweep file or an invalid case (each located in
        the sweep file), ``ScenarioError`` for a problem of the base scenario.
    """
    path = Path(path)
    text, located = _read_located(path)
    try:
        spec = SweepSpec.model_validate(located.data)
    except ValidationError as exc:
        raise SweepError(path, problems_from_validation(exc, located)) from None
    base_path = (path.parent / spec.scenario).resolve()
    if not base_path.is_file():
        raise SweepError(
            path,
            [_problem(located, ("scenario",), f"{base_path} is not a file (relative to {path})")],
        )
    base_file = read_scenario(base_path, check_solvers=check_solvers)
    base = base_file.located.data
    varied = [*spec.grid, *(spec.samples.params if spec.samples else {})]
    problems = []
    for varied_path in varied:
        try:
            paths.get_path(base, varied_path)
        except paths.PathError as exc:
            problems.append(_problem(located, _key_loc(spec, varied_path), str(exc)))
    if problems:
        raise SweepError(path, problems)
    count = _count(spec)
    if count > MAX_CASES:
        raise SweepError(
            path,
            [_problem(located, ("grid",), f"expands to {count:,} cases; at most {MAX_CASES:,}")],
        )
    if spec.seed is not None and spec.seed + count - 1 > MAX_SEED:
        raise SweepError(
            path,
            [
                _problem(
                    located,
                    ("seed",),
                    f"seed + case number must stay a 64-bit seed (at most {MAX_SEED}); with "
                    f"{counted(count, 'case')} give a seed of at most {MAX_SEED - count + 1}",
                )
            ],
        )
    sweep = Sweep(path, text, spec, base_path, base, varied, list(_cases(spec)))
    problems = value_problems(sweep, located)
    if problems:
        raise SweepError(path, problems, "nothing was run")
    _check_cases(sweep, located, check_solvers)
    return sweep


INT64 = (-(2**63), 2**63 - 1)
"""The integers a results column holds (Parquet int64): a varied value or a seed beyond them
could not be stored, and every result of the sweep was lost at the first row group."""


def value_problems(sweep: Sweep, located: yaml_positions.Located) -> list[Problem]:
    """The sweep's values that no case could run with or store, each located at its key:
    the one place for checks of the values themselves (before any case is built).

    Checked: an integer (a varied value, the sweep's ``seed`` and the seeds it gives the
    cases, a base scenario's ``noise.seed`` or ``disturbance.seed``) beyond the 64-bit
    integers of the results' columns (:data:`INT64`).
    """
    low, high = INT64
    problems: list[Problem] = []

    def beyond(value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and not low <= value <= high

    def refuse(loc: tuple, what: str, value: int) -> None:
        problems.append(
            _problem(
                located,
                loc,
                f"{what} {value} is beyond the 64-bit integers the results store ({low} to "
                f"{high}); choose a smaller value",
            )
        )

    for varied_path in sweep.varied:
        for case in sweep.cases:
            value = case.values.get(varied_path)
            if beyond(value):
                refuse(_key_loc(sweep.spec, varied_path), f"{varied_path}:", value)
                break
    seed = sweep.spec.seed
    if seed is not None:
        last = seed + max(len(sweep.cases) - 1, 0)
        if beyond(seed) or beyond(last):
            refuse(("seed",), "seed: the cases' seeds reach", seed if beyond(seed) else last)
    for seed_path in PERTURBATION_SEEDS:
        value = paths.get_path(sweep.base, seed_path)
        if beyond(value) and seed_path not in sweep.varied and seed is None:
            refuse(("scenario",), f"{sweep.base_path}: {seed_path}:", value)
    return problems


def _read_located(path: Path) -> tuple[str, yaml_positions.Located]:
    """The sweep file's text and parsed document, read as scenario files are (bounded,
    UTF-8, a safe and strict YAML loader)."""
    try:
        text = read_text(path)
    except FileNotFoundError:
        raise SweepError(path, ["the file does not exist; check the path"]) from None
    except InputFileError as exc:
        raise SweepError(path, [str(exc)]) from None
    try:
        located = yaml_positions.load(text)
    except (yaml_positions.YAMLSyntaxError, yaml_positions.TooLargeError) as exc:
        where = exc.position
        prefix = "is not valid YAML: " if isinstance(exc, yaml_positions.YAMLSyntaxError) else ""
        raise SweepError(
            path,
            [
                Problem(
                    prefix + exc.message,
                    "",
                    None if where is None else where.line,
                    None if where is None else where.column,
                )
            ],
        ) from None
    if not isinstance(located.data, dict):
        raise SweepError(
            path, [Problem("must be a YAML mapping with keys scenario, grid, samples", "", 1, 1)]
        )
    if located.duplicates:
        raise SweepError(
            path,
            [
                Problem(
                    f"duplicate key (first at line {d.first.line}); YAML would keep only the "
                    "last one",
                    ".".join(str(p) for p in d.path),
                    d.again.line,
                    d.again.column,
                )
                for d in located.duplicates
            ],
        )
    return text, located


def _problem(located: yaml_positions.Located, loc: tuple, message: str) -> Problem:
    position = located.position(loc)
    return Problem(
        message,
        ".".join(str(p) for p in loc),
        None if position is None else position.line,
        None if position is None else position.column,
    )


def _key_loc(spec: SweepSpec, varied_path: str) -> tuple:
    if varied_path in spec.grid:
        return ("grid", varied_path)
    return ("samples", "params", varied_path)


def _count(spec: SweepSpec) -> int:
    grid = math.prod(len(v) for v in spec.grid.values()) if spec.grid else 0
    n = spec.samples.n if spec.samples else 0
    if spec.samples is None:
        return grid
    if not spec.grid:
        return n
    return grid * n if spec.samples.combine == "cross" else grid + n


def _cases(spec: SweepSpec) -> Iterator[Case]:
    """Every case in order: the grid's product (the last path fastest); samples crossed with
    every grid point (the same draws at each) or added after the grid."""
    grid_points: list[dict[str, Any]] = [
        dict(zip(spec.grid, combo, strict=True)) for combo in itertools.product(*spec.grid.values())
    ]
    draws: list[dict[str, Any]] = []
    if spec.samples is not None:
        rng = np.random.default_rng(spec.samples.seed)
        columns = {p: d.draw(rng, spec.samples.n) for p, d in spec.samples.params.items()}
        draws = [{p: columns[p][j] for p in columns} for j in range(spec.samples.n)]
    if not draws:
        combos = grid_points
    elif not grid_points:
        combos = draws
    elif spec.samples is not None and spec.samples.combine == "add":
        combos = grid_points + draws
    else:
        combos = [{**g, **d} for g in grid_points for d in draws]
    for index, values in enumerate(combos):
        yield Case(index, values)


def _check_cases(sweep: Sweep, located: yaml_positions.Located, check_solvers: bool) -> None:
    """Build and validate every case; raise ``SweepError`` listing the invalid ones."""
    problems: list[Problem] = []
    invalid = 0
    solver_configs: dict[str, tuple] = {}
    index_form = {p: _index_path(sweep.base, p) for p in sweep.varied}
    for case in sweep.cases:
        data = sweep.case_data(case)
        try:
            scenario = Scenario.model_validate(data)
        except ValidationError as exc:
            invalid += 1
            if invalid <= _SHOWN_CASES:
                first = problems_from_validation(exc)[0]
                problems.append(_case_problem(sweep, located, case, first, index_form))
            continue
        choice = scenario.solver
        key = json.dumps(choice.model_dump(mode="json"), sort_keys=True)
        solver_configs.setdefault(key, (case, choice))
    if not problems and check_solvers:
        for case, choice in solver_configs.values():
            message = _solver_problem(choice)
            if message is not None:
                invalid += 1
                problem = Problem(message, "solver")
                problems.append(_case_problem(sweep, located, case, problem, index_form))
    if problems:
        are = "is" if invalid == 1 else "are"
        note = f"{invalid} of the {counted(len(sweep.cases), 'case')} {are} invalid"
        if invalid > len(problems):
            note += f" ({len(problems)} shown)"
        raise SweepError(sweep.path, problems, note + "; nothing was run")


def _case_problem(
    sweep: Sweep,
    located: yaml_positions.Located,
    case: Case,
    problem: Problem,
    index_form: dict[str, str],
) -> Problem:
    """``problem`` of ``case``'s scenario, located at the key of the varied path it is about
    (at the sweep's ``scenario`` key otherwise)."""
    loc: tuple = ("scenario",)
    where = problem.location
    for varied_path, indexed in index_form.items():
        if where == indexed or where.startswith(indexed + "."):
            where = varied_path + where[len(indexed) :]  # robots.1.mass: robots.follower1.mass
            if varied_path in case.values:
                loc = _key_loc(sweep.spec, varied_path)
            break
    position = located.position(loc)
    return Problem(
        f"case {case.index} ({describe(case.values)}): {where}: {problem.message}",
        ".".join(str(p) for p in loc),
        None if position is None else position.line,
        None if position is None else position.column,
    )


def _index_path(base: dict, varied_path: str) -> str:
    """``robots.follower1.mass`` as validation locations read it: ``robots.1.mass``."""
    parts = paths.split(varied_path)
    node: Any = base
    out = []
    for part in parts:
        if isinstance(node, list):
            named = [
                i for i, item in enumerate(node) if isinstance(item, Mapping) and "name" in item
            ]
            index = next((i for i in named if str(node[i]["name"]) == part), None)
            if index is None and part.isdigit():
                index = int(part)
            if index is None or index >= len(node):
                return varied_path
            out.append(str(index))
            node = node[index]
        else:
            out.append(part)
            node = node.get(part) if isinstance(node, Mapping) else None
    return ".".join(out)


def _solver_problem(choice: Any) -> str | None:
    """Why the solver configuration cannot be used, or None."""
    from formcli.solvers.registry import check_solver, registered_solvers

    known = registered_solvers()
    checks = [(choice.name, dict(choice.options))]
    if choice.fallback is not None:
        checks.append((choice.fallback.fallback, dict(choice.fallback.options)))
    for name, options in checks:
        if name not in known:
            return f"unknown solver '{name}'; registered solvers: {', '.join(sorted(known))}"
        try:
            check_solver(name, options)
        except SolverSetupError as exc:
            return exc.message
    return None


__all__ = [
    "Case",
    "Draw",
    "Samples",
    "Sweep",
    "SweepError",
    "SweepSpec",
    "UserError",
    "describe",
    "read_sweep",
]
