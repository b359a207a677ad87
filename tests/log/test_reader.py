"""Tests of formcli.log.reader: round trip, unfinished files, errors and summary."""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_user_error, invoke
from foreign_logs import foreign_schema, write_foreign_log
from log_records import DT, INSPECT_ROBOT_KEYS, assert_steps_are_the_arrays, make_info, make_step
from mcap.writer import Writer
from paths import PAPER

from formcli.log.reader import LogError, read_log, summarize, summarize_file
from formcli.log.writer import RunLogWriter, partial_path
from formcli.records import RunInfo, RunSummary, StepRecord


def write_log(path: Path, n: int, snapshot: Path | None = None) -> tuple[RunInfo, list[StepRecord]]:
    """Write n synthetic steps; ``snapshot`` gets a copy of the partial file before close."""
    info = make_info(n)
    steps = [make_step(k, info) for k in range(n)]
    w = RunLogWriter(path, info)
    for s in steps:
        w.write_step(s)
    if snapshot is not None:  # what a run killed at this point leaves behind
        snapshot.write_bytes(partial_path(path).read_bytes())
    w.close(RunSummary("completed", n, "all steps", extra={"wall_s": 1.5}))
    return info, steps


def check_steps(log, steps: list[StepRecord]) -> None:
    """Every logged field equals the record it came from, for the first len(log) steps."""
    k = log.steps
    for i, info in enumerate(log.info.robots):
        r = log.robots[info.name]
        recs = [s.robots[i] for s in steps[:k]]
        assert r.info == info
        np.testing.assert_array_equal(r.step, np.arange(k))
        np.testing.assert_array_equal(r.time, [s.time for s in steps[:k]])
        np.testing.assert_array_equal(r.state, np.array([x.state for x in recs]).reshape(k, 5))
        np.testing.assert_array_equal(r.torque, np.array([x.torque for x in recs]).reshape(k, 2))
        np.testing.assert_array_equal(
            r.reference, np.array([x.reference for x in recs]).reshape(k, 3)
        )
        np.testing.assert_array_equal(r.distance, [x.distance for x in recs])
        np.testing.assert_array_equal(r.desired_distance, [x.desired_distance for x in recs])
        np.testing.assert_array_equal(r.distance_error, [x.distance_error for x in recs])
        np.testing.assert_allclose(r.angle_deg, [math.degrees(x.angle) for x in recs])
        np.testing.assert_allclose(
            r.desired_angle_deg, [math.degrees(x.desired_angle) for x in recs]
        )
        np.testing.assert_allclose(
            r.angle_error_deg, [math.degrees(x.angle_error) for x in recs], atol=1e-12
        )
        np.testing.assert_array_equal(r.converged, [x.solve.converged for x in recs])
        np.testing.assert_array_equal(r.iterations, [x.solve.iterations for x in recs])
        np.testing.assert_array_equal(r.residual, [x.solve.residual for x in recs])
        np.testing.assert_allclose(r.solve_time_ms, [x.solve.solve_time * 1e3 for x in recs])
        assert r.status == [x.solve.status for x in recs]
        assert r.policy == [x.solve.policy for x in recs]
        np.testing.assert_allclose(
            r.tracking_error, [math.hypot(*(x.state[:2] - x.reference[:2])) for x in recs]
        )
        assert r.state.dtype == float and r.iterations.dtype == np.int64


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info, steps = write_log(path, 20)
    log = read_log(path)
    assert log.finished
    assert log.info == info
    assert log.result == RunSummary("completed", 20, "all steps", extra={"wall_s": 1.5})
    assert log.steps == 20
    assert list(log.robots) == ["leader", "follower1", "follower2"]
    assert log.topics["/scene"] == "foxglove.SceneUpdate"
    assert log.topics["/tf"] == "foxglove.FrameTransforms"
    assert log.topics["/robots/follower2/state"] == "formcli.RobotStep"
    assert log.topics["/robots/follower2/solver"] == "formcli.SolverStep"
    check_steps(log, steps)
    # the angle error wraps: 3.1 - (-3.1) is about -0.083 rad, not 6.2
    assert abs(log.robots["follower1"].angle_error_deg[0]) < 10
    assert log.topics["/events"] == "foxglove.Log"
    assert log.torque_limits is None  # the synthetic scenario text is not a scenario


def test_torque_limits_and_policy_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info = make_info(3, scenario_text=PAPER.read_text())
    steps = [make_step(k, info) for k in range(3)]
    r = steps[1].robots[2]
    robots = (*steps[1].robots[:2], replace(r, solve=replace(r.solve, policy="fallback:osqp")))
    steps[1] = replace(steps[1], robots=robots)
    with RunLogWriter(path, info) as w:
        for s in steps:
            w.write_step(s)
    log = read_log(path)
    lo, hi = log.torque_limits
    np.testing.assert_array_equal(lo, [-0.5, -0.5])
    np.testing.assert_array_equal(hi, [0.5, 0.5])
    assert log.robots["follower2"].policy == ["", "fallback:osqp", ""]
    check_steps(log, steps)


def test_truncated_file_reads_what_it_can(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _, steps = write_log(path, 300)  # several 64 KiB chunks
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = read_log(cut)
    assert not log.finished and log.result is None
    assert 0 < log.steps < 300
    assert log.info.scenario_text == "name: chain\ndt: 0.05\n"
    check_steps(log, steps)
    assert summarize(log)["status"] == "unfinished"


def test_unclosed_partial_file(tmp_path: Path) -> None:
    killed = tmp_path / ".killed.mcap.partial"
    _, steps = write_log(tmp_path / "run.mcap", 300, snapshot=killed)
    log = read_log(killed)
    assert not log.finished and 0 < log.steps <= 300
    check_steps(log, steps)


def test_not_mcap(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("hello\n")
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(path)


def _other_mcap(path: Path) -> Path:
    """An MCAP file that is not a formcli log (metadata only)."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("something", {"a": "b"})
        w.finish()
    return path


def test_mcap_but_not_formcli(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="not a formcli run log"):
        read_log(_other_mcap(tmp_path / "other.mcap"))
    assert issubclass(LogError, ValueError)


def test_summarize(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    info, steps = write_log(path, 20)
    s = summarize(read_log(path))
    json.dumps(s)  # JSON-able
    assert set(s) == {
        "scenario",
        "solver",
        "steps",
        "dt",
        "status",
        "finished",
        "robots",
        "solver_stats",
        "message",
        "formation",
        "safety",
        "problems",
    }
    assert s["problems"] == []  # every record was readable
    assert summarize_file(path) == s  # the streamed summary is the same
    assert set(s["formation"]) == {
        "reached",
        "tolerance",
        "robots",
        "held",
        "run_status",
        "reason",
        "broken_after_settling",
    }
    assert list(s["formation"]["robots"]) == ["follower1", "follower2"]  # not the root leader
    assert s["message"] == "all steps"  # the run's closing message
    assert s["solver_stats"]["policy_uses"] == {}  # no step used a failure policy

    assert (s["scenario"], s["solver"], s["steps"], s["dt"]) == ("chain", "sdnn", 20, DT)
    assert (s["status"], s["finished"]) == ("completed", True)
    assert list(s["robots"]) == ["leader", "follower1", "follower2"]
    keys = INSPECT_ROBOT_KEYS
    for i, r in enumerate(info.robots):
        got = s["robots"][r.name]
        assert set(got) == keys
        assert (got["role"], got["leader"]) == (r.role, r.leader)
        recs = [st.robots[i] for st in steps]
        tau = np.array([x.torque for x in recs])
        state = np.array([x.state for x in recs])
        assert got["tau_r"] == [tau[:, 0].min(), tau[:, 0].max()]
        assert got["tau_l"] == [tau[:, 1].min(), tau[:, 1].max()]
        assert got["speed"] == [state[:, 3].min(), state[:, 3].max()]
        assert got["omega"] == [state[:, 4].min(), state[:, 4].max()]
        if r.leader is None:
            assert got["final_distance_error_m"] is None
            assert got["final_angle_error_deg"] is None
        else:
            assert got["final_distance_error_m"] == pytest.approx(recs[-1].distance_error)
            assert got["final_angle_error_deg"] == pytest.approx(math.degrees(recs[-1].angle_error))
    solves = [x.solve for st in steps for x in st.robots]
    times = np.array([x.solve_time * 1e3 for x in solves])
    iters = np.array([x.iterations for x in solves])
    stats = s["solver_stats"]
    assert stats["solve_time_ms"]["median"] == pytest.approx(np.median(times))
    assert stats["solve_time_ms"]["p99"] == pytest.approx(np.percentile(times, 99))
    assert stats["solve_time_ms"]["max"] == pytest.approx(times.max())
    assert stats["iterations"] == {"median": np.median(iters), "max": int(iters.max())}
    assert stats["not_converged"] == sum(not x.converged for x in solves) == 12


def _written(path: Path, info: RunInfo, steps: list[StepRecord]) -> Path:
    """``path``, a log of ``steps``."""
    with RunLogWriter(path, info) as writer:
        for step in steps:
            writer.write_step(step)
    return path


def test_summarize_counts_failure_policy_uses(tmp_path: Path) -> None:
    info = make_info(6)
    steps = []
    for k in range(6):
        step = make_step(k, info)
        policy = {1: "hold", 2: "hold", 4: "fallback:osqp"}.get(k, "")
        robots = tuple(
            replace(r, solve=replace(r.solve, policy=policy)) if i == 1 else r
            for i, r in enumerate(step.robots)
        )
        steps.append(replace(step, robots=robots))
    path = _written(tmp_path / "policies.mcap", info, steps)
    uses = summarize(read_log(path))["solver_stats"]["policy_uses"]
    assert uses == {"fallback:osqp": 1, "hold": 2}


def test_summarize_counts_an_answer_a_fallback_gave_as_not_converged(tmp_path: Path) -> None:
    # The record of a fallback step is the fallback's converged answer; the run's solver still
    # failed that QP, as it did a "hold" step's (whose record is its own failed answer).
    info = make_info(6)
    steps = []
    for k in range(1, 5):  # make_step: every QP of steps 1-4 converged
        step = make_step(k, info)
        solve = step.robots[1].solve
        if k == 2:
            solve = replace(solve, policy="fallback:osqp")
        elif k == 3:
            solve = replace(solve, status="max_iter", converged=False, policy="hold")
        robots = tuple(replace(r, solve=solve) if i == 1 else r for i, r in enumerate(step.robots))
        steps.append(replace(step, robots=robots))
    path = _written(tmp_path / "fallback.mcap", info, steps)
    stats = summarize(read_log(path))["solver_stats"]
    assert stats["not_converged"] == 2
    assert stats["policy_uses"] == {"fallback:osqp": 1, "hold": 1}


@pytest.mark.parametrize("skipped_policy", ["", "abort"])  # "abort": logs of formcli <= 0.1.0
def test_summarize_leaves_out_robots_skipped_by_an_abort(
    tmp_path: Path, skipped_policy: str
) -> None:
    info = make_info(3)
    steps = [make_step(k, info) for k in range(1, 3)]  # steps 1, 2: every QP converged
    last = steps[-1]
    failed = replace(last.robots[0].solve, status="max_iter", converged=False, policy="abort")
    skipped = replace(failed, status="skipped", iterations=0, residual=math.nan, solve_time=0.0)
    robots = (
        replace(last.robots[0], solve=failed),
        *(replace(r, solve=replace(skipped, policy=skipped_policy)) for r in last.robots[1:]),
    )
    steps[-1] = replace(last, robots=robots)
    path = _written(tmp_path / "aborted.mcap", info, steps)
    stats = summarize(read_log(path))["solver_stats"]
    assert stats["not_converged"] == 1
    assert stats["policy_uses"] == {"abort": 1}
    solved = [r.solve for s in steps for r in s.robots if r.solve.status != "skipped"]
    assert len(solved) == 4
    assert stats["iterations"]["median"] == np.median([s.iterations for s in solved])
    times = [s.solve_time * 1e3 for s in solved]
    assert stats["solve_time_ms"]["median"] == pytest.approx(np.median(times))
    assert stats["solve_time_ms"]["max"] == pytest.approx(max(times))


# -- corrupt, foreign and huge logs (issue 11 rows 8 and 16) --------------------------------


def test_one_corrupt_message_is_skipped_and_said(tmp_path: Path) -> None:
    path = write_foreign_log(tmp_path / "other.mcap", 10, {("/robots/follower1/state", 4)})
    log = read_log(path)
    assert log.steps == 9 and 4 not in log.robots["leader"].step
    assert log.problems == (
        "1 message(s) of /robots/follower1/state could not be decoded and were skipped",
    )
    summary = summarize_file(path)
    assert summary["steps"] == 9 and summary["problems"] == list(log.problems)
    result = invoke("inspect", path)
    assert result.exit_code == 0 and "could not be decoded" in result.output
    assert "Traceback" not in result.output


def test_a_foreign_schema_is_skipped_and_nothing_readable_exits_2(tmp_path: Path) -> None:
    path = write_foreign_log(tmp_path / "other.mcap", 5, state_schema=foreign_schema())
    log = read_log(path)
    assert log.steps == 0
    assert any("lacks the fields" in p and "/state" in p for p in log.problems)
    for command in ("inspect", "plot"):
        assert_user_error(invoke(command, path), str(path), "lacks the fields")


def test_a_schema_with_mistyped_fields_is_refused(tmp_path: Path) -> None:
    from google.protobuf.descriptor_pb2 import FieldDescriptorProto

    from formcli.log.reader import _STATE_FIELDS

    text = FieldDescriptorProto.TYPE_STRING
    schema = foreign_schema(fields=tuple(_STATE_FIELDS), kind=text)  # every field, as text
    path = write_foreign_log(tmp_path / "other.mcap", 3, state_schema=schema)
    assert any("of another type" in p for p in read_log(path).problems)


@pytest.mark.parametrize("dt", ["nan", "-1", "inf"])
def test_a_bad_dt_in_the_metadata_is_said_not_fatal(tmp_path: Path, dt: str) -> None:
    path = write_foreign_log(tmp_path / "other.mcap", 4, metadata={"dt": dt})
    result = invoke("inspect", path, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["dt"] is None if dt != "-1" else summary["dt"] == -1.0
    assert summary["steps"] == 4 and "not a positive number" in summary["problems"][0]
    plotted = invoke("plot", path, "--out", tmp_path / "plots")
    assert plotted.exit_code == 0 and "not a positive number" in plotted.output


@pytest.mark.parametrize("what", ["dir", "fifo", "missing", "empty", "text"])
def test_inspect_of_what_is_not_a_log(tmp_path: Path, what: str) -> None:
    path = tmp_path / "thing"
    if what == "dir":
        path.mkdir()
    elif what == "fifo":
        os.mkfifo(path)
    elif what == "empty":
        path.write_bytes(b"")
    elif what == "text":
        path.write_text("robots: []\n")
    for command in ("inspect", "plot"):
        assert_user_error(invoke(command, path), str(path))


def test_summary_memory_does_not_grow_with_steps(tmp_path: Path, monkeypatch) -> None:
    """Issue 11 row 8: the streamed summary's peak memory is the same for a log 4 times
    longer (a small exact-quantile budget makes the test's logs exceed it), while the
    array reader's grows: the measure can see growth."""
    import tracemalloc

    from formcli.log import reader as log_reader

    monkeypatch.setattr(log_reader, "EXACT_VALUES", 256)
    _warm_readers(tmp_path)
    peaks = {}
    for n in (500, 2000):
        path = tmp_path / f"run{n}.mcap"
        write_log(path, n)
        for name, fn in (("stream", summarize_file), ("arrays", read_log)):
            tracemalloc.start()
            fn(path)
            peaks[name, n] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    assert peaks["stream", 2000] < 1.2 * peaks["stream", 500], peaks
    assert peaks["arrays", 2000] > 2.5 * peaks["arrays", 500], peaks  # the measure works
    # beyond the exact budget, quantiles stay within the stated relative error
    exact = summarize(read_log(tmp_path / "run2000.mcap"))["solver_stats"]["solve_time_ms"]
    streamed = summarize_file(tmp_path / "run2000.mcap")["solver_stats"]["solve_time_ms"]
    for key in ("median", "p99"):
        assert streamed[key] == pytest.approx(exact[key], rel=log_reader.QUANTILE_RELATIVE_ERROR)
    assert streamed["max"] == exact["max"]


def test_the_streamed_summary_blocks_by_robot_steps(tmp_path: Path, monkeypatch) -> None:
    """Issue 22: a streamed summary holds at most ``_BLOCK_RECORDS`` robot-steps of decoded
    records (256 steps of 10,000 robots were 5 GB); blocks of one step or of many give the
    same summary."""
    from formcli.log import reader as log_reader

    path = tmp_path / "run.mcap"
    info, _ = write_log(path, 40)
    whole = summarize_file(path)
    robots = len(info.robots)
    monkeypatch.setattr(log_reader, "_BLOCK_RECORDS", robots)  # one step a block
    blocks: list[int] = []
    flush = log_reader._StepStream.flush

    def counted(self):
        blocks.append(len(self.block))
        flush(self)

    monkeypatch.setattr(log_reader._StepStream, "flush", counted)
    assert summarize_file(path) == whole
    assert max(blocks) == 1 and sum(blocks) == 40


def test_read_log_holds_the_arrays_it_returns_not_the_messages(tmp_path: Path) -> None:
    """Issue 22: ``read_log`` (the API's read-back) keeps each record as a row of numbers
    while it reads: its peak memory grows with the steps by little more than the arrays it
    returns (a decoded protobuf message per record took about 1 KB)."""
    import tracemalloc

    peaks, held = {}, {}
    for n in (300, 1200):
        path = tmp_path / f"run{n}.mcap"
        write_log(path, n)
        tracemalloc.start()
        log = read_log(path)
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        held[n] = sum(
            a.nbytes + 16 * len(r.status)  # (and the two lists of string references)
            for r in log.robots.values()
            for a in vars(r).values()
            if isinstance(a, np.ndarray)
        )
    growth, arrays = peaks[1200] - peaks[300], held[1200] - held[300]
    assert arrays > 0 and growth < 3 * arrays, (growth, arrays)


def test_histogram_quantiles_match_numpy_within_the_stated_error(monkeypatch) -> None:
    from formcli.log import reader as log_reader

    monkeypatch.setattr(log_reader, "EXACT_VALUES", 100)
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.lognormal(-2.0, 1.0, 5000), np.zeros(40)])
    q = log_reader._Quantiles()
    for part in np.array_split(values, 7):
        q.add(part)
    rel = log_reader.QUANTILE_RELATIVE_ERROR
    assert q.quantile(0.5) == pytest.approx(np.median(values), rel=rel)
    assert q.quantile(0.99) == pytest.approx(np.percentile(values, 99), rel=rel)
    assert q.maximum() == values.max()


# ------------------------------------------------ decompression bombs (issue 24)


def _bomb_chunk(claimed: int, zeros: int, compression: str = "zstd") -> bytes:
    """An MCAP chunk record whose ``zeros`` bytes of zeros compress to a few KiB, claiming
    ``claimed`` bytes decompressed (no CRC: the reader cannot refuse it by its checksum)."""
    import struct

    import zstandard

    compressor = zstandard.ZstdCompressor(level=19).compressobj()
    block = bytes(1 << 20)
    data = b"".join(compressor.compress(block) for _ in range(zeros >> 20)) + compressor.flush()
    name = compression.encode()
    body = (
        struct.pack("<QQQI", 0, 0, claimed, 0)
        + struct.pack("<I", len(name))
        + name
        + struct.pack("<Q", len(data))
        + data
    )
    return b"\x06" + struct.pack("<Q", len(body)) + body


def _with_chunk_after_header(log: Path, chunk: bytes, out: Path) -> Path:
    """``log`` with ``chunk`` inserted after its header record (the file stays readable
    linearly; its index no longer matches, which the reader does not need)."""
    import struct

    raw = log.read_bytes()
    start = 8  # the magic
    header_end = start + 9 + struct.unpack_from("<Q", raw, start + 1)[0]
    out.write_bytes(raw[:header_end] + chunk + raw[header_end:])
    return out


_PEAK_OF_CHILD = """
import resource, subprocess, sys
done = subprocess.run([sys.executable, *sys.argv[1:]], capture_output=True, text=True)
sys.stderr.write(done.stderr)
sys.stdout.write(done.stdout.rstrip("\\n") + "\\n")
sys.stdout.write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
sys.exit(done.returncode)
"""
"""``python -c _PEAK_OF_CHILD ARGS`` runs ``python ARGS``, prints its output, then its peak
resident memory (KiB) alone on the last line."""


@pytest.mark.parametrize("claimed_mib", [1024, 17])
def test_a_chunk_that_expands_beyond_the_limit_is_a_corrupt_chunk(tmp_path, claimed_mib):
    import subprocess
    import sys
    import time

    from formcli.log.reader import MAX_CHUNK_BYTES

    log = tmp_path / "good.mcap"
    write_log(log, 6)
    claimed = claimed_mib << 20
    assert claimed > MAX_CHUNK_BYTES
    bomb = _with_chunk_after_header(log, _bomb_chunk(claimed, claimed), tmp_path / "bomb.mcap")
    assert bomb.stat().st_size < log.stat().st_size + 64 * 1024  # a few KiB of zeros
    start = time.perf_counter()
    # (inspect's own peak, reported by a parent of its own: this process's RUSAGE_CHILDREN
    # is the largest of every child the suite has run so far, which may exceed the bound)
    result = subprocess.run(
        [sys.executable, "-c", _PEAK_OF_CHILD, "-m", "formcli", "inspect", str(bomb), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    elapsed = time.perf_counter() - start
    assert result.returncode == 0, result.stderr
    output, _, peak = result.stdout.rpartition("\n")
    peak_kib = int(peak)
    summary = json.loads(output)
    assert summary["steps"] == 6  # every real step is still read
    bad = [p for p in summary["problems"] if "1 corrupt chunk " in p]
    assert bad and bad[0].endswith("no step of the 6 steps the run logged is missing"), bad
    # bounded: the old reader took 1.1 GB and 114 s for 1 GiB of zeros; the limit's 16 MiB
    # and a Python start-up are far below these bounds on any machine
    assert elapsed < 60
    assert peak_kib < 600 * 1024, f"{peak_kib} KiB"


def _chunk_offsets(raw: bytes) -> list[int]:
    """The offsets of the chunk records of an MCAP file's data section, in file order."""
    import struct

    offsets, at = [], 8  # after the magic
    while at + 9 <= len(raw):
        opcode, length = raw[at], struct.unpack_from("<Q", raw, at + 1)[0]
        if opcode == 0x06:
            offsets.append(at)
        elif opcode == 0x02:  # the footer
            break
        at += 9 + length
    return offsets


def test_a_corrupt_chunk_says_how_many_steps_it_took_or_that_none_is_missing(tmp_path):
    """Issue 24: a corrupt chunk's message said "their steps are missing" even when no step
    was (a chunk of zeros, above). A chunk that held steps: the count of steps missing, the
    same from both readers; one that held none: "no step ... is missing"."""
    n = 300
    log = tmp_path / "good.mcap"
    write_log(log, n)
    raw = bytearray(log.read_bytes())
    chunks = _chunk_offsets(bytes(raw))
    assert len(chunks) >= 3, len(chunks)
    middle = chunks[len(chunks) // 2]
    raw[middle + 200] ^= 0xFF  # inside its compressed records: the CRC no longer matches
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(raw))
    read = read_log(broken)
    assert 0 < read.steps < n
    missing = n - read.steps
    said = [p for p in read.problems if "corrupt chunk" in p]
    assert len(said) == 1 and said[0].startswith("1 corrupt chunk (the first at about byte "), said
    assert said[0].endswith(
        f"could not be read and was skipped; {missing} steps of the {n} steps the run logged "
        "are missing"
    ), said
    summary = summarize_file(broken)
    assert summary["steps"] == read.steps
    assert [p for p in summary["problems"] if "corrupt chunk" in p] == said


def _warm_readers(tmp_path: Path) -> None:
    """Read a small log with every reader once, so that a memory measure that follows does
    not count what their first call allocates for good (protobuf classes, decoders)."""
    from formcli.log.reader import iter_steps

    path = tmp_path / "warm.mcap"
    write_log(path, 20)
    read_log(path), summarize_file(path), list(iter_steps(path))


def test_the_steps_one_at_a_time_are_the_logs_arrays(tmp_path: Path) -> None:
    """Issue 22: ``iter_steps`` (the API's ``read_steps``) reads a log a step at a time with
    the numbers of ``read_log``, of a finished log, a killed run's partial file and a cut
    one (the steps every robot logged)."""
    killed = tmp_path / ".killed.mcap.partial"
    path = tmp_path / "run.mcap"
    _, steps = write_log(path, 300, snapshot=killed)
    assert assert_steps_are_the_arrays(path) == 300
    assert 0 < assert_steps_are_the_arrays(killed) <= 300
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    assert 0 < assert_steps_are_the_arrays(cut) < 300


def test_the_steps_one_at_a_time_hold_one_step(tmp_path: Path) -> None:
    """The iteration's memory does not grow with the steps, ``read_log``'s does. Its peak
    depends on where the chunks end (measured 0.36-0.72 MB from 300 to 9,600 steps of this
    log, not growing), so it is held to a bound twice that, which ``read_log`` passes by
    3,000 steps (6.7 MB)."""
    import tracemalloc

    from formcli.log.reader import iter_steps

    _warm_readers(tmp_path)
    peaks = {}
    for n in (300, 3000):
        path = tmp_path / f"run{n}.mcap"
        write_log(path, n)
        for name, read in (("steps", lambda p: sum(1 for _ in iter_steps(p))), ("log", read_log)):
            tracemalloc.start()
            read(path)
            peaks[name, n] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    assert peaks["log", 3000] > 4e6, peaks  # (the measure works: 10x the steps, arrays held)
    assert max(peaks["steps", 300], peaks["steps", 3000]) < 1.5e6, peaks


def test_the_steps_of_what_is_not_a_formcli_log_are_refused(tmp_path: Path) -> None:
    from formcli.log.reader import iter_steps

    notes = tmp_path / "notes.mcap"
    notes.write_text("hello\n")
    with pytest.raises(LogError, match="not an MCAP file"):
        next(iter_steps(notes))
    with pytest.raises(LogError, match="not a formcli run log"):
        list(iter_steps(_other_mcap(tmp_path / "other.mcap")))
