"""Hostile YAML for formcli.scenario.yaml_positions: every document ends in data or in an error
with a position, never in a RecursionError, a ConstructorError traceback or an endless expansion
(issue 11, rows 1-3 and 5). The limits are formcli.scenario.limits'."""

from __future__ import annotations

import math

import pytest
import yaml

from formcli.scenario import yaml_positions
from formcli.scenario.limits import MAX_DEPTH, MAX_NODES

Y = yaml_positions


def _refused(text: str, kind: type[Exception], *words: str) -> Exception:
    with pytest.raises(kind) as info:
        Y.load(text)
    for word in words:
        assert word in info.value.message, info.value.message
    return info.value


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 500, 5000])
@pytest.mark.parametrize("open_, close", [("[", "]"), ("{a: ", "}")])
def test_deep_nesting_is_refused_at_any_depth(depth, open_, close):
    error = _refused(f"robots: {open_ * depth}1{close * depth}", Y.TooLargeError, "deep")
    assert error.position is not None and error.position.line == 1


def test_nesting_up_to_the_limit_is_read():
    depth = MAX_DEPTH - 2  # nodes on the path: the top mapping, the lists, the scalar
    data = Y.load(f"a: {'[' * depth}1{']' * depth}").data["a"]
    for _ in range(depth):
        data = data[0]
    assert data == 1
    _refused(f"a: {'[' * (depth + 1)}1{']' * (depth + 1)}", Y.TooLargeError, "deep")


@pytest.mark.parametrize(
    "text",
    [
        # each alias adds a level: no text nesting, deep once expanded
        "".join(f"x{i}: &x{i} [{f'*x{i - 1}' if i else 1}]\n" for i in range(MAX_DEPTH + 5)),
        # merge keys chained: flattening would recurse as deep
        "".join(f"x{i}: &x{i} {{{f'<<: *x{i - 1}, ' if i else ''}k{i}: 1}}\n" for i in range(300)),
    ],
    ids=["alias-chain", "merge-chain"],
)
def test_depth_counts_aliases_and_merges(text):
    _refused(text, Y.TooLargeError, "deep")


@pytest.mark.parametrize(
    "text, line",
    [
        ("robots: &r [*r]", 1),
        ("a: &a {b: *a}", 1),
        ("a: &a {<<: *a}", 1),  # a mapping merged into itself
        ("x: 1\nrobots: &r\n  - name: a\n  - [1, [2, *r]]\n", 2),
        ("a: &a\n  b: &b {c: [*a]}\n", 1),
    ],
)
def test_alias_inside_its_own_anchor_is_refused(text, line):
    error = _refused(text, Y.TooLargeError, "refers to its own anchor", "without end")
    assert error.position is not None and error.position.line == line


def test_shared_aliases_are_read():
    data = Y.load("a: &a [1, 2]\nb: [*a, *a]\nc: &m {x: 1}\nd: {<<: *m, y: 2}\n").data
    assert data["b"] == [[1, 2], [1, 2]] and data["d"] == {"x": 1, "y": 2}


def _laughs(fan: int, levels: int = 10) -> str:
    """``levels`` lists of ``fan`` aliases each: ``fan ** (levels + 1)`` leaves once expanded."""
    lines = [f"l0: &l0 [{', '.join(['1'] * fan)}]"]
    for i in range(1, levels + 1):
        lines.append(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * fan)}]")
    return "\n".join(lines)


def _leaves(value: object) -> int:
    return sum(_leaves(v) for v in value) if isinstance(value, list) else 1


def test_alias_expansion_is_bounded():
    _refused(_laughs(10), Y.TooLargeError, f"{MAX_NODES:,} YAML nodes")  # 10**10 nodes


def test_a_small_alias_expansion_is_read():
    # l0 has 2 leaves, each level doubles them
    assert _leaves(Y.load(_laughs(2)).data["l10"]) == 2**11


def test_a_long_list_is_refused_while_composing():
    _refused("a: [" + "0, " * (MAX_NODES + 10) + "]", Y.TooLargeError, "YAML nodes")


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("a:\n  <<: 5\n", 2, "expected a mapping or list of mappings for merging"),
        ("a:\n  <<: [1, 2]\n", 2, "expected a mapping for merging"),
        ("a:\n  <<: [{x: 1}, [3]]\n", 2, "expected a mapping for merging"),
        ("a:\n  b: 1\n  <<: text\n", 3, "merging"),
        ("a:\n  <<: null\n", 2, "merging"),
    ],
)
def test_bad_merge_keys_are_syntax_errors(text, line, words):
    error = _refused(text, Y.YAMLSyntaxError, words)
    assert error.position is not None and error.position.line == line


@pytest.mark.parametrize(
    "text, value",
    [
        ("a: yes", "yes"),
        ("a: no", "no"),
        ("a: on", "on"),
        ("a: off", "off"),
        ("a: y", "y"),
        ("a: 1:20", "1:20"),  # YAML 1.1 base 60 (80)
        ("a: 1_000", "1_000"),
        ("a: 0b101", "0b101"),
        ("a: 2024-01-01", "2024-01-01"),  # YAML 1.1 timestamp
        ("a: =", "="),
        ("a: True", True),
        ("a: FALSE", False),
        ("a: 017", 17),  # YAML 1.1 octal (15)
        ("a: 0o17", 15),
        ("a: 0x1F", 31),
        ("a: -3", -3),
        ("a: 1e3", 1000.0),
        ("a: -2.5E-3", -2.5e-3),
        ("a: .5", 0.5),
        ("a: -.inf", -math.inf),
        ("a: ~", None),
        ("a: NULL", None),
        ("a:", None),
    ],
)
def test_scalars_follow_the_yaml_1_2_core_schema(text, value):
    data = Y.load(text).data["a"]
    assert data == value and type(data) is type(value)


@pytest.mark.parametrize(
    "text, words",
    [
        ("a: !!bool yes", "not a boolean"),
        ("a: !!int 1:20", "not an integer"),
        ("a: !!int 0b1", "not an integer"),
        ("a: !!float 1:20", "not a number"),
        ("a: !!float abc", "not a number"),
        ("a: !!binary aGVsbG8=", "could not determine a constructor"),
        ("a: !!timestamp 2024-01-01", "could not determine a constructor"),
        ("a: !!set {x, y}", "could not determine a constructor"),
        ("a: !!omap [{x: 1}]", "could not determine a constructor"),
        ("a: !custom 1", "could not determine a constructor"),
    ],
)
def test_tags_outside_the_core_schema_are_refused(text, words):
    error = _refused(text, Y.YAMLSyntaxError, words)
    assert error.position is not None and error.position.line == 1


def test_explicit_core_tags_are_read():
    data = Y.load("a: !!int '12'\nb: !!float 2\nc: !!str 5\nd: !!bool true\n").data
    assert data == {"a": 12, "b": 2.0, "c": "5", "d": True}


def test_an_integer_of_too_many_digits_is_a_clear_error():
    error = _refused("a: " + "9" * 5000, Y.YAMLSyntaxError, "not a usable integer", "5000 char")
    assert len(error.message) < 300


@pytest.mark.parametrize(
    "value",
    ["0o17", "1e3", "017", "yes", "1:20", ".5", "+.inf", "~", "True", "null", "x", 3, 1.5, None],
)
def test_the_dumper_writes_what_the_loader_reads_back(value):
    text = yaml.dump({"a": value}, Dumper=Y.SafeDumper)
    back = Y.load(text).data["a"]
    assert back == value and type(back) is type(value)
