"""Tests of formcli.log.epoch and of log times: epoch + scenario time, old logs still read."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, invoke
from log_records import decode_all, make_info, make_step
from mcap.reader import make_reader
from paths import PAPER

from formcli.golden import compare_logs
from formcli.log.epoch import EPOCH_ENV, EpochError, parse_epoch, run_epoch_ns
from formcli.log.reader import read_log, summarize_file
from formcli.log.writer import RunLogWriter
from formcli.records import RunSummary

NEW_YEAR_2026 = 1_767_225_600  # 2026-01-01T00:00:00Z in s


@pytest.mark.parametrize(
    ("text", "ns"),
    [
        ("0", 0),
        ("1767225600", NEW_YEAR_2026 * 10**9),
        ("2026-01-01T00:00:00Z", NEW_YEAR_2026 * 10**9),
        ("2026-01-01T00:00:00", NEW_YEAR_2026 * 10**9),  # no zone: UTC
        ("2026-01-01T01:00:00+01:00", NEW_YEAR_2026 * 10**9),
        (" 2026-01-01T00:00:00.250Z ", NEW_YEAR_2026 * 10**9 + 250_000_000),
    ],
)
def test_parse_epoch(text: str, ns: int) -> None:
    assert parse_epoch(text) == ns


@pytest.mark.parametrize("text", ["abc", "-1", "1e9", "1969-12-31T23:59:59Z", str(2**62)])
def test_bad_epochs_are_refused(text: str) -> None:
    with pytest.raises(EpochError, match=EPOCH_ENV):
        parse_epoch(text)


def test_run_epoch_is_the_wall_clock_in_whole_seconds() -> None:
    before = time.time_ns() // 10**9 * 10**9
    epoch = run_epoch_ns({})
    assert before <= epoch <= time.time_ns() and epoch % 10**9 == 0
    assert run_epoch_ns({EPOCH_ENV: "12"}) == 12 * 10**9
    assert run_epoch_ns({EPOCH_ENV: "  "}) >= epoch  # blank: unset, the wall clock


def _write(path: Path, epoch: int, n: int = 5) -> Path:
    info = make_info(n)
    with RunLogWriter(path, info, epoch_ns=epoch) as w:
        for k in range(n):
            w.write_step(make_step(k, info))
        w.close(RunSummary("completed", n))
    return path


def test_log_times_are_epoch_plus_scenario_time(tmp_path: Path) -> None:
    epoch = NEW_YEAR_2026 * 10**9
    path = _write(tmp_path / "r.mcap", epoch)
    for d in decode_all(path):
        assert d.log_time == d.publish_time >= epoch
        if d.schema == "formcli.RobotStep":
            assert d.log_time == epoch + round(d.message.time * 1e9)
        if d.topic == "/tf":
            stamp = d.message.transforms[0].timestamp
            assert stamp.seconds * 10**9 + stamp.nanos == d.log_time  # Foxglove's lookups
        if d.topic == "/scene/static":
            assert d.log_time == epoch
            assert all(e.timestamp.seconds == NEW_YEAR_2026 for e in d.message.entities)
    with path.open("rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert [a.log_time for a in reader.iter_attachments()] == [epoch]
    assert meta["formcli.run"]["log_epoch_ns"] == str(epoch)
    log = read_log(path)
    assert log.log_epoch_ns == epoch
    assert list(log.robots["leader"].time) == pytest.approx([0.0, 0.05, 0.1, 0.15, 0.2])


def test_old_and_new_logs_read_and_compare_alike(tmp_path: Path) -> None:
    """A log at epoch 0 (as before) and one at 2026 hold the same run: the readers and the
    golden comparison see no difference."""
    old = _write(tmp_path / "old.mcap", 0)
    new = _write(tmp_path / "new.mcap", NEW_YEAR_2026 * 10**9)
    assert read_log(old).log_epoch_ns == 0
    assert summarize_file(old) == summarize_file(new)
    assert compare_logs(old, new) is None
    assert compare_logs(new, old) is None
    shifted = _write(tmp_path / "shifted.mcap", NEW_YEAR_2026 * 10**9 + 1)
    assert compare_logs(new, shifted) is None  # only the epoch moved


def test_run_uses_the_wall_clock_or_formcli_epoch(tmp_path: Path) -> None:
    before = time.time_ns()
    out = tmp_path / "now.mcap"
    assert invoke("run", PAPER, "--out", out, "--steps", "2").exit_code == 0
    epoch = read_log(out).log_epoch_ns
    assert before // 10**9 * 10**9 <= epoch <= time.time_ns()
    fixed = tmp_path / "fixed.mcap"
    result = invoke_env({EPOCH_ENV: "0"}, "run", PAPER, "--out", fixed, "--steps", "2")
    assert result.exit_code == 0, result.output
    first = next(d for d in decode_all(fixed) if d.topic == "/robots/leader/state")
    assert first.log_time == 0 and read_log(fixed).log_epoch_ns == 0


def test_a_bad_formcli_epoch_is_a_user_error(tmp_path: Path) -> None:
    out = tmp_path / "r.mcap"
    result = invoke_env({EPOCH_ENV: "yesterday"}, "run", PAPER, "--out", out, "--steps", "2")
    assert_user_error(result, EPOCH_ENV, "ISO 8601")
    args = ("compare", PAPER, "--solvers", "sdn", "--steps", "2", "--out-dir", tmp_path / "c")
    assert_user_error(invoke_env({EPOCH_ENV: "yesterday"}, *args), EPOCH_ENV)
    assert list(tmp_path.iterdir()) == []


def invoke_env(env: dict[str, str], *args: object):
    from cli_helpers import runner

    from formcli.cli.main import app

    return runner.invoke(app, [str(a) for a in args], env=env)
