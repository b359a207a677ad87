"""Tests of formcli.errors and formcli.scenario.yaml_positions: where a problem is, how it reads."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from formcli.errors import (
    NonFiniteValue,
    Problem,
    RunAborted,
    ScenarioError,
    SolverFailed,
    UserError,
    problems_from_validation,
)
from formcli.scenario import yaml_positions

TEXT = """\
base: &base
  mass: 1
  radius: 2
robots:
  - name: a
    <<: *base
    mass: 3
  - name: b
mpc: {horizon: 3, Q: [1, 2,
  3]}
leader_reference:
  type: circle
  radius: -1
solver:
  options: {tol: [1]}
"""


@pytest.fixture(scope="module")
def located() -> yaml_positions.Located:
    return yaml_positions.load(TEXT)


def test_keys_and_items_have_their_line_and_column(located):
    P = yaml_positions.Position
    assert located.keys[("robots",)] == P(4, 1)
    assert located.keys[("robots", 0)] == P(5, 5)  # the item: its first key
    assert located.keys[("robots", 1, "name")] == P(8, 5)
    assert located.keys[("mpc", "Q", 2)] == P(10, 3)  # a flow list across two lines
    assert located.keys[("robots", 0, "mass")] == P(7, 5)  # its own key overrides the merge
    assert located.keys[("robots", 0, "radius")] == P(3, 3)  # merged: where it is written
    assert located.data["robots"][0] == {"name": "a", "mass": 3, "radius": 2}
    assert located.duplicates == []  # overriding a merged key is not a duplicate


@pytest.mark.parametrize(
    ("loc", "path", "line"),
    [
        (("mpc", "Q", 2, "float"), ("mpc", "Q", 2), 10),  # a union member under a scalar
        (("leader_reference", "circle", "radius"), ("leader_reference", "radius"), 13),
        (("leader_reference", "circle", "speed"), ("leader_reference", "speed"), 11),  # missing
        (("solver", "options", "tol", "float"), ("solver", "options", "tol"), 15),
        (("simulation",), ("simulation",), 1),  # a missing section: the document
        (("robots", 1, "mass"), ("robots", 1, "mass"), 8),  # missing in an item
        ((), (), 1),
    ],
)
def test_resolve_maps_validation_locations_to_file_paths(located, loc, path, line):
    found, position = located.resolve(loc)
    assert found == path
    assert position is not None and position.line == line


def test_position_of_a_path_falls_back_to_its_ancestors(located):
    assert located.position(("mpc", "R")).line == 9
    assert located.position(("nothing", "here")).line == 1


def test_duplicate_keys_are_found():
    located = yaml_positions.load("a: 1\nb:\n  c: 1\n  c: 2\na: 3\n")
    assert sorted((d.path, d.first.line, d.again.line) for d in located.duplicates) == [
        (("a",), 1, 5),
        (("b", "c"), 3, 4),
    ]
    assert located.data == {"a": 3, "b": {"c": 2}}


def test_numbers_in_exponent_form_are_numbers():
    data = yaml_positions.load("a: 1e3\nb: 1.0e-9\nc: -2E+4\nd: 10\ne: 1e\nf: .inf\n").data
    assert data == {"a": 1000.0, "b": 1e-9, "c": -2e4, "d": 10, "e": "1e", "f": float("inf")}
    assert isinstance(data["d"], int)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("a: [1,\n", 2, "expected the node content"),
        ("a: b: c\n", 1, "mapping values are not allowed"),
        ("--- 1\n--- 2\n", 2, "another document"),
        ("a: !!python/name:os.system x\n", 1, "could not determine a constructor"),
        ("a: *nothing\n", 1, "undefined alias"),
        ("? [1, 2]\n: x\n", 1, "unhashable key"),
    ],
)
def test_syntax_errors_have_a_position(text, line, words):
    with pytest.raises(yaml_positions.YAMLSyntaxError) as info:
        yaml_positions.load(text)
    assert info.value.position is not None and info.value.position.line == line
    assert words in info.value.message


def test_empty_document():
    located = yaml_positions.load("# nothing\n")
    assert located.data is None


def test_problem_format_and_order(tmp_path):
    path = tmp_path / "s.yaml"
    assert Problem("bad", "mpc.horizon", 3, 5).format(path) == f"{path}:3:5: mpc.horizon: bad"
    assert Problem("bad").format(path) == f"{path}: bad"
    error = ScenarioError(
        path, [Problem("second", "b", 9, 1), "whole file", Problem("first", "a", 2, 3)]
    )
    assert isinstance(error, UserError) and error.exit_code == 2
    assert str(error).splitlines() == [
        f"{path}: 3 problems:",
        f"  {path}: whole file",
        f"  {path}:2:3: a: first",
        f"  {path}:9:1: b: second",
    ]
    assert str(ScenarioError(path, ["only one"])) == f"{path}: only one"


class _Inner(BaseModel):
    model_config = ConfigDict(extra="forbid")
    value: float | int | str | bool
    count: int = 0


class _Outer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    inner: _Inner


def test_union_members_become_one_problem_and_unknown_keys_get_a_hint():
    text = "inner:\n  value: [1]\n  cuont: 2\n"
    located = yaml_positions.load(text)
    with pytest.raises(ValidationError) as info:
        _Outer.model_validate(located.data)

    def keys(path):
        return ["value", "count"] if path == ("inner",) else None

    problems = problems_from_validation(info.value, located, keys)
    assert [(p.location, p.line) for p in problems] == [("inner.value", 2), ("inner.cuont", 3)]
    assert problems[0].message.count("; or ") == 3  # float, int, str, bool
    assert "found [1]" in problems[0].message
    assert (
        problems[1].message == "unknown key (did you mean 'count'?); expected one of: value, count"
    )


def test_a_field_named_first_in_a_model_error_moves_into_the_location():
    class M(BaseModel):
        a: int

        def model_post_init(self, context: object) -> None:
            raise ValueError("a: must be even")

    with pytest.raises(ValidationError) as info:
        M.model_validate({"a": 1})
    (problem,) = problems_from_validation(info.value)
    assert (problem.location, problem.message) == ("a", "must be even")


def test_list_lengths_and_short_pairs_read_as_plain_words():
    class M(BaseModel):
        points: list[tuple[float, float]] = Field(min_length=2)

    text = "points: [[0, 0], [1]]\n"
    located = yaml_positions.load(text)
    with pytest.raises(ValidationError) as info:
        M.model_validate(located.data)
    (problem,) = problems_from_validation(info.value, located)
    assert problem.location == "points.1"
    assert problem.message == "too few values: value 1 (counting from 0) is missing"
    with pytest.raises(ValidationError) as info:
        M.model_validate({"points": [[0, 0]]})
    (problem,) = problems_from_validation(info.value)
    assert problem.message == "should have at least 2 items (found 1)"  # not pydantic's "List"


def test_a_name_pattern_and_the_failure_policy_read_as_words():
    from formcli.scenario import Scenario

    data = {"robots": [{"name": "lead er"}], "solver": {"on_failure": "retry"}}
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    messages = {p.location: p.message for p in problems_from_validation(info.value)}
    assert messages["robots.0.name"] == (
        "should contain only letters, digits and the characters _ . - (no spaces or other "
        "characters) (found 'lead er')"
    )  # not the regular expression
    policy = next(m for loc, m in messages.items() if loc.startswith("solver.on_failure"))
    assert policy.startswith("should be 'abort' or 'hold', or a mapping {fallback: NAME}")
    assert policy.endswith("(found 'retry')")


def test_run_aborted_carries_robot_step_and_exit_code():
    error = SolverFailed("it failed", "leader", 7)
    assert isinstance(error, RunAborted) and not isinstance(error, UserError)
    assert (error.robot, error.step, error.record, error.exit_code) == ("leader", 7, None, 3)
    assert str(NonFiniteValue("nan", "f1", 0)) == "nan"
