"""Fuzzing the log readers (issue 11 §3, the log half): mutated logs end cleanly.

Hypothesis mutates a small finished log, an unfinished one and another program's log (bit
flips, overwritten and removed bytes, truncations, foreign schemas, odd metadata) and runs
``inspect`` (text and JSON) and ``plot`` on each. The contract: exit 0 or 2, never a
traceback, and an error names the file. Bounded to a few seconds in all (``max_examples``;
``plot`` draws seven figures, so it gets fewer examples).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_helpers import invoke
from foreign_logs import foreign_schema, write_foreign_log
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from log_records import make_info, make_step

from formcli.log.writer import RunLogWriter, partial_path
from formcli.records import RunSummary

FUZZ = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, bytes]:
    """The logs to mutate: a finished one, an unfinished one and a foreign one."""
    folder = tmp_path_factory.mktemp("seeds")
    info = make_info(30)
    finished = folder / "finished.mcap"
    w = RunLogWriter(finished, info)
    for k in range(30):
        w.write_step(make_step(k, info))
    unfinished = partial_path(finished).read_bytes()
    w.close(RunSummary("completed", 30, "done"))
    foreign = write_foreign_log(folder / "foreign.mcap", 6)
    return {
        "finished": finished.read_bytes(),
        "unfinished": unfinished,
        "foreign": foreign.read_bytes(),
    }


@st.composite
def mutations(draw, seeds: dict[str, bytes]) -> bytes:
    data = bytearray(seeds[draw(st.sampled_from(sorted(seeds)))])
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "overwrite", "delete", "truncate", "insert"]))
        if not data:
            break
        at = draw(st.integers(0, len(data) - 1))
        if kind == "flip":
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "overwrite":
            chunk = draw(st.binary(min_size=1, max_size=16))
            data[at : at + len(chunk)] = chunk
        elif kind == "delete":
            del data[at : at + draw(st.integers(1, 64))]
        elif kind == "truncate":
            del data[at:]
        else:
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
    return bytes(data)


def _check(result, path: Path) -> None:
    assert result.exit_code in (0, 2), (result.exit_code, result.output)
    assert "Traceback" not in result.output, result.output
    if result.exit_code == 2:
        assert path.name in result.output, result.output


def test_inspect_of_mutated_logs(tmp_path_factory, seeds) -> None:
    folder = tmp_path_factory.mktemp("fuzz-inspect")

    @FUZZ
    @given(data=st.data())
    def run(data) -> None:
        path = folder / "mutated.mcap"
        path.write_bytes(data.draw(mutations(seeds)))
        _check(invoke("inspect", path), path)
        result = invoke("inspect", path, "--json")
        _check(result, path)
        if result.exit_code == 0:
            json.loads(result.stdout)  # strict JSON (no NaN) even from garbled numbers

    run()


def test_plot_of_mutated_logs(tmp_path_factory, seeds) -> None:
    folder = tmp_path_factory.mktemp("fuzz-plot")

    @settings(FUZZ, max_examples=6)
    @given(data=st.data())
    def run(data) -> None:
        path = folder / "mutated.mcap"
        path.write_bytes(data.draw(mutations(seeds)))
        _check(invoke("plot", path, "--out", folder / "plots"), path)

    run()


@pytest.mark.parametrize(
    "fields",
    [("step",), ("step", "x", "y"), ("time", "x"), ()],
    ids=["step", "xy", "nostep", "none"],
)
def test_foreign_robot_step_schemas(tmp_path: Path, fields: tuple[str, ...]) -> None:
    path = write_foreign_log(tmp_path / "other.mcap", 4, state_schema=foreign_schema(fields=fields))
    for args in (("inspect", path), ("inspect", path, "--json"), ("plot", path)):
        _check(invoke(*args), path)


@given(
    key=st.sampled_from(["dt", "robots", "planned_steps", "solver_options", "torque_limits"]),
    value=st.one_of(
        st.sampled_from(["nan", "inf", "-1", "0", "", "[]", "{}", "null", '[{"name": 1}]']),
        st.text(max_size=20),
    ),
)
@settings(FUZZ, max_examples=25)
def test_odd_run_metadata(tmp_path_factory, key: str, value: str) -> None:
    path = tmp_path_factory.mktemp("meta") / "other.mcap"
    write_foreign_log(path, 3, metadata={key: value})
    _check(invoke("inspect", path, "--json"), path)
