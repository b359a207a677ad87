"""Fuzzing of scenario files (issue 11, §3): hostile structure, types, sizes and YAML features.

Every generated file is given to ``formcli validate`` (a few to ``formcli run --steps 1``),
and the contract of docs/RELIABILITY.md is asserted for each:

- the exit code is 0 (valid) or 2 (bad input; 3 too for ``run``, a run that aborted);
- no traceback, and no exception escapes the command;
- a refusal is one ``error:`` paragraph that names the file;
- nothing is written but the log of a ``run`` that ran.

The number of examples per test is bounded (the whole file takes well under 30 s);
``FORMCLI_FUZZ_EXAMPLES=2000 pytest tests/scenario/test_fuzz_scenarios.py`` searches longer.
"""

from __future__ import annotations

import copy
import os
import tempfile
from pathlib import Path

import yaml
from cli_helpers import invoke
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from paths import PAPER

PAPER_TEXT = PAPER.read_text(encoding="utf-8")
PAPER_DATA = yaml.safe_load(PAPER_TEXT)
EXAMPLES = int(os.environ.get("FORMCLI_FUZZ_EXAMPLES", "30"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _check(text: str | bytes, *command: str, codes: tuple[int, ...] = (0, 2)) -> int:
    """Run ``formcli COMMAND FILE ...`` on a file holding ``text``; assert the contract."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.yaml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "replace"))
        log = Path(folder) / "out.mcap"
        args = [command[0], path, *command[1:]]
        if command[0] == "run":
            args += ["--out", log]
        result = invoke(*args)
        output = result.output
        assert result.exit_code in codes, output
        assert result.exception is None or isinstance(result.exception, SystemExit), output
        assert "Traceback" not in output, output
        if result.exit_code == 2:
            assert output.startswith("error: "), output
            assert str(path) in output, output
        written = sorted(p.name for p in Path(folder).iterdir())
        allowed = {"fuzz.yaml"} | ({"out.mcap"} if result.exit_code in (0, 3) else set())
        assert set(written) <= allowed, written
        return result.exit_code


# --------------------------------------------------------------------- hostile values

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=30),
    st.sampled_from(["yes", "no", "on", "off", "1:20", "0b101", "017", "0x1F", "2024-01-01"]),
    st.sampled_from(["[/]", "[bold]x", ":smile:", "\x00", "\u202e", "a" * 5000]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(data, prefix=()):
    """Every path of ``data`` (mapping keys and list indices), the top excluded."""
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for key, value in items:
        yield (*prefix, key)
        if isinstance(value, dict | list):
            yield from _paths(value, (*prefix, key))


PAPER_PATHS = list(_paths(PAPER_DATA))


def _is_number(data, path) -> bool:
    for part in path:
        data = data[part]
    return isinstance(data, int | float) and not isinstance(data, bool)


@st.composite
def mutated_papers(draw) -> dict:
    """The paper scenario with one to three fields replaced, removed or given a sibling."""
    data = copy.deepcopy(PAPER_DATA)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PAPER_PATHS))
        parent = data
        try:
            for part in path[:-1]:
                parent = parent[part]
            action = draw(st.sampled_from(["replace", "remove", "add"]))
            if action == "replace":
                parent[path[-1]] = draw(values)
            elif action == "remove" and isinstance(parent, dict):
                del parent[path[-1]]
            elif isinstance(parent, dict):
                parent[draw(st.text(min_size=1, max_size=8))] = draw(values)
            elif isinstance(parent, list):
                parent.append(draw(values))
        except (KeyError, IndexError, TypeError):
            pass  # an earlier mutation removed or replaced this path's parent
    return data


NUMBER_PATHS = [p for p in PAPER_PATHS if _is_number(PAPER_DATA, p)]


@st.composite
def scaled_papers(draw) -> dict:
    """The paper scenario with one to three of its numbers scaled by 10**-300 .. 10**300 or
    negated: mostly valid files whose runs meet extreme values."""
    data = copy.deepcopy(PAPER_DATA)
    for path in draw(st.lists(st.sampled_from(NUMBER_PATHS), min_size=1, max_size=3)):
        parent = data
        for part in path[:-1]:
            parent = parent[part]
        exponent = draw(st.sampled_from([-300, -30, -9, -3, 3, 9, 30, 300]))
        sign = draw(st.sampled_from([1, -1]))
        value = parent[path[-1]]
        parent[path[-1]] = sign * (value or 1.0) * 10.0**exponent
    return data


def _dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=10_000)


# ------------------------------------------------------------------ YAML-level attacks

YAML_SNIPPETS = [
    "robots: &r [*r]",
    "a: &a {<<: *a}",
    "robots:\n  - name: a\n    <<: 5\n",
    "robots:\n  - name: a\n    <<: [1, 2]\n",
    "robots: " + "[" * 200 + "]" * 200,
    "x: " + "{a: " * 100 + "1" + "}" * 100,
    "a: !!python/object/apply:os.system ['true']",
    "a: !!binary aGVsbG8=",
    "a: !!set {x, y}",
    "a: !!float 1:20",
    "a: !custom 1",
    "--- a\n--- b\n",
    "a: 1\na: 2\n",
    "\ufeffname: bom\n",
    "a: *undefined",
    "a: &x 1\nb: &x 2\n",
    "? [1, 2]\n: complex key\n",
    "a: 'unterminated",
    "\t- tab",
    "a: " + "9" * 5000,
]


@st.composite
def yaml_texts(draw) -> str:
    """The paper's text with hostile YAML spliced in: before it, after it, or for a value."""
    snippet = draw(st.sampled_from(YAML_SNIPPETS))
    where = draw(st.sampled_from(["alone", "before", "after", "value"]))
    if where == "alone":
        return snippet
    if where == "before":
        return snippet + "\n" + PAPER_TEXT
    if where == "after":
        return PAPER_TEXT + "\n" + snippet
    key = draw(st.sampled_from(["mass: 2.0", "horizon: 20", "dt: 0.05", "name: leader"]))
    inline = " ".join(snippet.split("\n")[0].split(": ", 1)[-1:])
    return PAPER_TEXT.replace(key, key.split(":")[0] + ": " + inline, 1)


@st.composite
def anchor_bombs(draw) -> str:
    """Aliases nested ``levels`` deep, ``fan`` per list: fan ** levels nodes once expanded."""
    fan, levels = draw(st.integers(2, 12)), draw(st.integers(2, 12))
    lines = [f"l0: &l0 [{', '.join(['0'] * fan)}]"]
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * fan)}]" for i in range(1, levels + 1)]
    return "\n".join(lines) + "\n" + PAPER_TEXT


@st.composite
def sizes(draw) -> str:
    """Long lists, long strings, many robots, large horizons and durations."""
    kind = draw(st.sampled_from(["list", "string", "robots", "horizon", "duration", "dt"]))
    n = draw(st.integers(0, 6))
    if kind == "list":
        return "robots: [" + "1, " * (10**n) + "]"
    if kind == "string":
        return PAPER_TEXT.replace("name: paper", "name: '" + "x" * (10**n) + "'", 1)
    if kind == "robots":
        robots = "".join(f"  - name: r{i}\n" for i in range(min(10**n, 1500)))
        return PAPER_TEXT.replace("robots:\n", "robots:\n" + robots, 1)
    if kind == "horizon":
        return PAPER_TEXT.replace("horizon: 20", f"horizon: {10**n * 7}", 1)
    if kind == "duration":
        return PAPER_TEXT.replace("duration: 20.0", f"duration: 1e{draw(st.integers(0, 400))}")
    return PAPER_TEXT.replace("dt: 0.05", f"dt: 1e-{draw(st.integers(0, 400))}", 1)


# ----------------------------------------------------------------------------- tests


@FUZZ
@given(st.one_of(mutated_papers(), scaled_papers()))
def test_validate_keeps_the_contract_on_mutated_scenarios(data):
    _check(_dump(data), "validate")


@FUZZ
@given(values)
def test_validate_keeps_the_contract_on_arbitrary_documents(data):
    _check(_dump(data), "validate")


@FUZZ
@given(st.one_of(yaml_texts(), anchor_bombs()))
def test_validate_keeps_the_contract_on_hostile_yaml(text):
    _check(text, "validate")


@settings(FUZZ, max_examples=max(EXAMPLES // 4, 8))
@given(sizes())
def test_validate_keeps_the_contract_on_sizes(text):
    _check(text, "validate")


@settings(FUZZ, max_examples=max(EXAMPLES // 8, 4))
@given(st.binary(max_size=200))
def test_validate_keeps_the_contract_on_bytes(raw):
    _check(raw, "validate")


@settings(FUZZ, max_examples=max(EXAMPLES // 8, 4))
@given(st.one_of(mutated_papers(), scaled_papers()))
def test_run_one_step_keeps_the_contract(data):
    _check(_dump(data), "run", "--steps", "1", codes=(0, 2, 3))
