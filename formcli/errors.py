"""Errors the CLI reports without a traceback.

``UserError`` (exit 2): bad input a user can fix before a run starts; ``ScenarioError`` lists
every problem of a scenario file as ``FILE:LINE:COLUMN: field.path: what is wrong (found ...)``.
``RunAborted`` (exit 3): a run that started and had to stop (a QP the solver did not solve
under ``on_failure: abort``, a non-finite number); the log is finalised with status
``"aborted"``.

Messages count in words: :func:`counted` (``1 step``, ``2 steps``) is the one place for the
singular and the plural. The module imports nothing of formcli at run time: every layer
raises these errors.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # (pydantic is imported by whoever validates, not by every command)
    from pydantic import ValidationError

    from formcli.records import StepRecord
    from formcli.scenario.yaml_positions import Located


def counted(count: int, noun: str, plural: str | None = None, grouped: bool = False) -> str:
    """``count`` followed by ``noun``, in the plural unless ``count`` is 1.

    Parameters
    ----------
    count : int
    noun : str
        The singular (``"step"``, ``"QP"``).
    plural : str, optional
        The plural when it is not ``noun + "s"`` (``"entries"``).
    grouped : bool
        Write the count with thousands separators (``12,000``).

    Examples
    --------
    >>> counted(1, "step"), counted(0, "robot"), counted(12000, "case", grouped=True)
    ('1 step', '0 robots', '12,000 cases')
    """
    word = noun if count == 1 else (plural or f"{noun}s")
    return f"{count:,} {word}" if grouped else f"{count} {word}"


_FIELD_PREFIX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*): (.*)$", re.DOTALL)

#: Error type of the scenario's own cross-field rules (their messages are complete).
RULE_ERROR = "scenario_rule"

#: What names (of robots, in topics and in the formation) may be made of.
NAME_PATTERN = r"^[A-Za-z0-9_.-]+$"

#: A pattern's rule in words, for its errors (Pydantic quotes the regular expression).
_PATTERN_WORDS = {
    NAME_PATTERN: "should contain only letters, digits and the characters _ . - "
    "(no spaces or other characters)",
}

#: The other forms of a union whose member (by its tag, the scenario models'
#: ``Tag``) rejected a value: Pydantic's message lists that member's values only.
_UNION_ALTERNATIVES = {
    "abort_or_hold": "or a mapping {fallback: NAME} to solve the QP again with solver NAME "
    "(with optional options and then: abort or hold)",
}

KnownKeys = Callable[[tuple[Hashable, ...]], Sequence[str] | None]


class UserError(Exception):
    """An error the user can fix; ``str()`` is the whole message."""

    exit_code = 2

    def lines(self) -> list[str]:
        """The message's lines as the terminal shows them: one, unless a subclass lists
        several (a newline inside a quoted path or name is part of its line, and the
        terminal escapes it)."""
        return [str(self)]


class SolverSetupError(UserError):
    """A solver that cannot be made: unknown, not installed, or its options rejected.

    ``loc`` is the scenario field it comes from (``("solver", "options")`` ...), or None when
    it comes from the command line (``--solver``).
    """

    def __init__(self, message: str, loc: tuple[Hashable, ...] | None) -> None:
        super().__init__(message)
        self.message = message
        self.loc = loc


@dataclass(frozen=True)
class Problem:
    """One problem of a scenario file.

    Attributes
    ----------
    message : str
        What is wrong, what was expected and what was found.
    location : str
        Dotted path of the field in the file (``mpc.horizon``, ``robots.1.mass``); "" for
        the file as a whole.
    line, column : int or None
        1-based position of the field's key (or of the offending text) in the file.
    """

    message: str
    location: str = ""
    line: int | None = None
    column: int | None = None

    def format(self, path: Path | str) -> str:
        """``FILE:LINE:COLUMN: location: message`` (the parts that are known)."""
        where = str(path) if self.line is None else f"{path}:{self.line}:{self.column}"
        return (
            f"{where}: {self.location}: {self.message}"
            if self.location
            else (f"{where}: {self.message}")
        )

    def sort_key(self) -> tuple[int, int]:
        return (self.line or 0, self.column or 0)


class ScenarioError(UserError):
    """A scenario file that cannot be used, with every problem found in it."""

    def __init__(self, path: Path | str, problems: Sequence[Problem | str]) -> None:
        self.path = Path(path)
        items = [p if isinstance(p, Problem) else Problem(p) for p in problems]
        self.problems: list[Problem] = sorted(items, key=Problem.sort_key)
        super().__init__(self._format())

    def _format(self) -> str:
        return "\n".join(self.lines())

    def lines(self) -> list[str]:
        """One line per problem, under a heading when there are several."""
        if len(self.problems) == 1:
            return [self.problems[0].format(self.path)]
        lines = [f"{self.path}: {len(self.problems)} problems:"]
        return lines + [f"  {p.format(self.path)}" for p in self.problems]

    @classmethod
    def from_validation(
        cls,
        path: Path | str,
        exc: ValidationError,
        located: Located | None = None,
        known_keys: KnownKeys | None = None,
    ) -> ScenarioError:
        """Every error of a Pydantic validation, located in the file when ``located`` is given.

        Parameters
        ----------
        path : Path or str
            The scenario file.
        exc : ValidationError
        located : yaml_positions.Located, optional
            The parsed file with the positions of its keys.
        known_keys : callable, optional
            ``known_keys(path)`` -> the keys allowed in the mapping at ``path`` (for the
            message of an unknown key).
        """
        return cls(path, problems_from_validation(exc, located, known_keys))


def problems_from_validation(
    exc: ValidationError, located: Located | None = None, known_keys: KnownKeys | None = None
) -> list[Problem]:
    """The problems of a Pydantic ``ValidationError``, one per field (see ``from_validation``).

    Errors of the members of one union at one field (``float | int | str | bool``) are merged
    into one problem that lists what each member expected.
    """
    merged: dict[tuple, Problem] = {}
    for err in exc.errors():
        loc = tuple(err["loc"])
        message = err["msg"].removeprefix("Value error, ")
        # A model-level check may name its field first ("control_horizon: ..."): move it into
        # the location so every message reads "section.field: problem".
        named = _FIELD_PREFIX.match(message) if err["type"] == "value_error" else None
        if named:
            loc = (*loc, named[1])
            message = named[2]
        if located is not None:
            file_path, position = located.resolve(loc)
        else:
            file_path, position = loc, None
        location = ".".join(str(part) for part in file_path) or "(top level)"
        if named:  # the input is the whole model's, not this field's
            err = {**err, "type": RULE_ERROR}
        message = _describe(err, message, file_path, known_keys)
        key = (location, err["type"] == RULE_ERROR)
        if key in merged and err["type"] != RULE_ERROR:
            previous = merged[key]
            if message not in previous.message:
                merged[key] = Problem(f"{previous.message}; or {message}", *_rest(previous))
            continue
        if key in merged:  # two rules on one field: keep both
            key = (location, len(merged))
        line = None if position is None else position.line
        column = None if position is None else position.column
        merged[key] = Problem(message, location, line, column)
    return list(merged.values())


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'CLOSEST'?)`` for the choice closest to a misspelt ``word``, or ""
    when none is close (difflib's ratio >= 0.6)."""
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def unknown_solver(name: str, known: Iterable[str]) -> str:
    """The message for a solver name that is not registered, with the closest one."""
    known = sorted(known)
    return f"unknown solver '{name}'{did_you_mean(name, known)}; registered solvers: " + (
        ", ".join(known)
    )


def _rest(problem: Problem) -> tuple[str, int | None, int | None]:
    return problem.location, problem.line, problem.column


def _describe(err: Any, message: str, file_path: tuple, known_keys: KnownKeys | None) -> str:
    kind = err["type"]
    if kind == RULE_ERROR:
        return message
    if kind == "extra_forbidden":
        text = "unknown key; remove it or check its spelling against `formcli schema`"
        allowed = known_keys(tuple(file_path[:-1])) if known_keys else None
        if allowed:
            hint = did_you_mean(str(file_path[-1]), allowed)
            text = f"unknown key{hint}; expected one of: {', '.join(allowed)}"
        return text
    if kind == "missing":
        position = err.get("loc", ())[-1:]
        if position and isinstance(position[0], int):  # a short [x, y]-like tuple
            return f"too few values: value {position[0]} (counting from 0) is missing"
        return "required field is missing"
    if kind in ("too_short", "too_long"):
        ctx = err.get("ctx", {})
        bound = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        most = "at least" if kind == "too_short" else "at most"
        return (
            f"should have {most} {bound} item{'s' if bound != 1 else ''} "
            f"(found {ctx.get('actual_length', '?')})"
        )
    if kind == "union_tag_invalid":
        ctx = err.get("ctx", {})
        return (
            f"unknown {ctx.get('discriminator', 'type')} {ctx.get('tag', '')!r}; expected one of: "
            f"{ctx.get('expected_tags', '')}"
        )
    if kind == "union_tag_not_found":
        ctx = err.get("ctx", {})
        return f"the key {ctx.get('discriminator', 'type')} is missing (it names the variant)"
    if kind == "model_type":
        found = _yaml_kind(type(err.get("input")).__name__)
        return f"should be a mapping of `key: value` entries (found a {found})"
    if kind == "string_pattern_mismatch":
        message = _PATTERN_WORDS.get(err.get("ctx", {}).get("pattern"), message)
    message = message.replace("Input should be", "should be", 1)
    tag = err.get("loc", ())[-1:]
    if kind == "literal_error" and tag and tag[0] in _UNION_ALTERNATIVES:
        message += f", {_UNION_ALTERNATIVES[tag[0]]}"
    if "input" in err:
        found = repr(err["input"])
        if len(found) <= 60:
            message += f" (found {found})"
    return message


def _yaml_kind(python_type: str) -> str:
    return {
        "list": "list",
        "str": "string",
        "int": "number",
        "float": "number",
        "bool": "boolean",
        "NoneType": "null",
    }.get(python_type, python_type)


class RunAborted(Exception):
    """A run that had to stop before its end; the log is finalised with status "aborted".

    Attributes
    ----------
    robot : str
        The robot concerned.
    step : int
        The control step (from 0).
    record : StepRecord or None
        A record of the failed step to log, when it has one (the solver failure's: every
        robot's state at the start of the step; nothing of the step was applied).
    """

    exit_code = 3

    def __init__(
        self, message: str, robot: str, step: int, record: StepRecord | None = None
    ) -> None:
        super().__init__(message)
        self.robot = robot
        self.step = step
        self.record = record


class SolverFailed(RunAborted):
    """A QP the solver did not solve, under ``on_failure: abort`` (or a failed fallback)."""


class NonFiniteValue(RunAborted):
    """A state, input, reference or QP entry that is not a finite number."""
