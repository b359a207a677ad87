"""Tests of formcli.scenario.yaml_plain: a plain document reads as the very data the full
loader constructs, anything else goes to the full loader, and positions are composed only
when asked for."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from formcli.scenario import read_scenario, yaml_plain, yaml_positions
from formcli.scenario.limits import MAX_DEPTH, MAX_NODES

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml")) + sorted(
    (ROOT / "benchmarks").glob("*.yaml")
)


def _plain(text: str):
    return yaml_plain.read_plain(text, MAX_DEPTH, MAX_NODES)


def _full(text: str):
    return yaml_positions._load_located(text)


def _same(a, b) -> bool:
    """Equal with the same types all the way down (``1 == 1.0 == True`` is not enough);
    NaN equals NaN."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


SCALARS = [
    "a: yes", "a: on", "a: 1:20", "a: 1_000", "a: 0b101", "a: 2024-01-01", "a: =", "a: True",
    "a: FALSE", "a: 017", "a: 0o17", "a: 0x1F", "a: -3", "a: 1e3", "a: -2.5E-3", "a: .5",
    "a: -.inf", "a: +.inf", "a: .NaN", "a: ~", "a: NULL", "a:", "a: '1'", 'a: "true"',
    "a: |\n  12\n",  "a: .", "a: +", "a: 1.", "a: null x", "a: nan", "a: <b",
    "1: one\n2.5: two\nfalse: three\n~: four\n", "a: [1, [2, {b: c}], []]\nd: {}\n",
    "--- \na: 1\n...\n", "- 1\n- x\n", "just text", "'quoted'", "12",
]  # fmt: skip


@pytest.mark.parametrize("text", SCALARS)
def test_a_plain_document_reads_as_the_full_loader_reads_it(text):
    data = _plain(text)
    assert data is not yaml_plain.NOT_PLAIN, text
    assert _same(data, _full(text).data), (data, _full(text).data)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_the_shipped_scenarios_read_the_same(path):
    text = path.read_text()
    data = _plain(text)
    if data is yaml_plain.NOT_PLAIN:  # (those that share parts by anchors)
        assert "&" in text
    else:
        assert _same(data, _full(text).data)


@pytest.mark.parametrize(
    "text",
    [
        "",  # no document: the full loader says what an empty file is
        "# nothing\n",
        "a: &x 1\nb: *x\n",  # anchors and aliases
        "a: {x: 1}\nb: {<<: {y: 2}}\n",  # a merge key
        "a: !!int '12'\n",  # a tag
        "a: !custom 1\n",
        "a: 1\na: 2\n",  # a key given twice
        "a: {b: 1, b: 1}\n",
        "1: x\n1.0: y\n",  # equal keys of different spelling
        "1: x\ntrue: y\n",
        "? [1, 2]\n: x\n",  # a complex key
        "? {a: 1}\n: x\n",
        "%YAML 1.2\n---\na: 1\n",  # a directive
        "a: 1\n---\nb: 2\n",  # two documents
        "a: [1, 2\n",  # not YAML
        "a: -",
        "a: 1\n\x07",  # a character YAML does not allow
        "a: " + "9" * 5000,  # an integer Python does not convert
        "a: " + "[" * (MAX_DEPTH - 2) + "1" + "]" * (MAX_DEPTH - 2),  # near the depth limit
    ],
)
def test_anything_else_goes_to_the_full_loader(text):
    assert _plain(text) is yaml_plain.NOT_PLAIN


def test_the_node_limit_sends_a_long_list_to_the_full_loader():
    text = "a: [" + "0, " * 50 + "]"
    assert _plain(text) is not yaml_plain.NOT_PLAIN
    assert yaml_plain.read_plain(text, MAX_DEPTH, 50) is yaml_plain.NOT_PLAIN


def test_duplicates_are_still_reported_by_the_full_loader():
    located = yaml_positions.load("a: 1\nb:\n  c: 1\n  c: 2\n")
    assert [(d.path, d.first.line, d.again.line) for d in located.duplicates] == [
        (("b", "c"), 3, 4)
    ]


def test_positions_are_those_of_the_full_loader_and_composed_on_first_use(monkeypatch):
    text = (ROOT / "scenarios" / "paper.yaml").read_text()
    calls = []
    full = yaml_positions._load_located
    monkeypatch.setattr(yaml_positions, "_load_located", lambda t: calls.append(1) or full(t))
    located = yaml_positions.load(text)
    assert not calls and located.duplicates == []
    reference = full(text)
    assert located.keys == reference.keys and located.values == reference.values
    assert located.mappings == reference.mappings and len(calls) == 1
    assert located.position(("robots", 1, "name")) == reference.position(("robots", 1, "name"))
    assert len(calls) == 1  # composed once
    stripped = located.without_positions()
    assert stripped.keys == dict.fromkeys(reference.keys) and stripped.values == {}


def test_a_valid_file_is_read_without_composing_its_positions(monkeypatch):
    calls = []
    monkeypatch.setattr(yaml_positions, "_load_located", lambda t: calls.append(t))
    read_scenario(ROOT / "scenarios" / "paper.yaml")
    assert calls == []
