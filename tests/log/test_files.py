"""Tests of formcli.log.files and the log's life cycle: links never followed, one run per log,
names that fit, nothing replaced without --force, and a full disk ending cleanly.

Each class is tried through the writer and through the command line (exit 2 for a path the
user can change, 5 for a log that cannot be written), and each checks that no other file
was created, changed or removed.
"""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from cli_helpers import assert_user_error, invoke
from log_records import make_info, make_step
from paths import PAPER

from formcli.log import writer as log_writer
from formcli.log.files import (
    PARTIAL_EXTRA,
    OutputBusy,
    OutputExists,
    OutputPathError,
    check_output,
    create_partial,
    name_max,
    partial_path,
    publish,
)
from formcli.log.reader import read_log
from formcli.log.writer import LOG_WRITE_FAILED, LogWriteError, RunLogWriter
from formcli.records import RunSummary


def _listing(folder: Path) -> dict[str, str]:
    """Every entry of ``folder``: name -> what it is (a link's target, a file's bytes)."""
    out = {}
    for entry in sorted(folder.iterdir()):
        if entry.is_symlink():
            out[entry.name] = f"link -> {os.readlink(entry)}"
        elif entry.is_file():
            out[entry.name] = entry.read_bytes()[:64].hex()
        else:
            out[entry.name] = "dir"
    return out


def _write(path: Path, n: int = 3, **kw: object) -> Path:
    info = make_info(n)
    with RunLogWriter(path, info, **kw) as w:
        for k in range(n):
            w.write_step(make_step(k, info))
    return path


# -- links ---------------------------------------------------------------------------------


def test_a_partial_link_is_never_followed(tmp_path: Path) -> None:
    """Issue 11 row 11: ``ln -s precious.txt .r.mcap.partial`` then ``run --force``."""
    precious = tmp_path / "precious.txt"
    precious.write_text("precious")
    partial = tmp_path / ".r.mcap.partial"
    partial.symlink_to(precious.name)
    out = tmp_path / "r.mcap"
    assert_user_error(invoke("run", PAPER, "--out", out, "--steps", "2"), "unfinished log")
    assert partial.is_symlink()  # refused without --force: nothing touched
    result = invoke("run", PAPER, "--out", out, "--steps", "2", "--force")
    assert result.exit_code == 0, result.output
    assert precious.read_text() == "precious"
    assert out.is_file() and not out.is_symlink()
    assert not os.path.lexists(partial)  # --force replaced the link itself
    assert sorted(p.name for p in tmp_path.iterdir()) == ["precious.txt", "r.mcap"]


def test_a_dangling_partial_link_creates_nothing_elsewhere(tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    target = elsewhere / "created.bin"
    partial = partial_path(work / "r.mcap")
    partial.symlink_to(target)
    with pytest.raises(OutputExists):
        RunLogWriter(work / "r.mcap", make_info())
    _write(work / "r.mcap", force=True)
    assert not target.exists() and list(elsewhere.iterdir()) == []
    assert read_log(work / "r.mcap").steps == 3


def test_a_target_link_is_refused_even_with_force(tmp_path: Path) -> None:
    precious = tmp_path / "precious.txt"
    precious.write_text("precious")
    link = tmp_path / "link.mcap"
    link.symlink_to(precious.name)
    before = _listing(tmp_path)
    result = invoke("run", PAPER, "--out", link, "--steps", "2", "--force")
    assert_user_error(result, "symbolic link", str(link))
    with pytest.raises(OutputPathError, match="symbolic link"):
        RunLogWriter(link, make_info(), force=True)
    assert _listing(tmp_path) == before


def test_partial_is_created_exclusively(tmp_path: Path) -> None:
    """The primitive itself: an existing name (file or link) is never opened."""
    path = tmp_path / "r.mcap"
    partial_path(path).symlink_to(tmp_path / "nowhere")
    with pytest.raises(OutputExists):
        create_partial(path, force=False)
    fd, partial = create_partial(path, force=True)
    try:
        assert not partial.is_symlink() and partial.is_file()
        assert not (tmp_path / "nowhere").exists()
    finally:
        os.close(fd)


# -- one run per log -----------------------------------------------------------------------


def test_a_second_writer_refuses_a_log_being_written(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    info = make_info()
    first = RunLogWriter(path, info)
    first.write_step(make_step(0, info))
    for force in (False, True):
        with pytest.raises(OutputBusy, match="another formcli run"):
            RunLogWriter(path, info, force=force)
        with pytest.raises(OutputBusy):
            check_output(path, force)
    first.close(RunSummary("completed", 1))
    assert read_log(path).steps == 1  # the first run's log is whole


_HOLDER = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {tests!r})
    from log_records import make_info, make_step
    from formcli.log.writer import RunLogWriter
    from formcli.records import RunSummary
    info = make_info(2)
    w = RunLogWriter({path!r}, info)
    w.write_step(make_step(0, info))
    print("writing", flush=True)
    sys.stdin.readline()  # hold the log open until told
    w.write_step(make_step(1, info))
    w.close(RunSummary("completed", 2, "first run"))
    """
)


def test_two_processes_on_one_out(tmp_path: Path) -> None:
    """Issue 11 row 12: the second run refuses with exit 2 while the first writes; the first
    run's log is published whole."""
    out = tmp_path / "r.mcap"
    code = _HOLDER.format(tests=str(Path(__file__).parents[1]), path=str(out))
    holder = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "writing"
        for extra in ((), ("--force",)):
            result = invoke("run", PAPER, "--out", out, "--steps", "2", *extra)
            assert_user_error(result, "another formcli run is writing this log")
        assert not out.exists()
    finally:
        holder.communicate("go\n", timeout=60)
    assert holder.returncode == 0
    log = read_log(out)
    assert log.finished and log.result.message == "first run" and log.steps == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.mcap"]


def test_publish_without_force_keeps_a_target_created_meanwhile(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    fd, partial = create_partial(path, force=False)
    try:
        os.write(fd, b"finished log")
        path.write_bytes(b"someone else's")
        with pytest.raises(OutputExists, match="kept as"):
            publish(fd, partial, path, force=False)
        assert path.read_bytes() == b"someone else's"
        assert partial.read_bytes() == b"finished log"
    finally:
        os.close(fd)


# -- names ---------------------------------------------------------------------------------


def test_names_too_long_for_the_partial_file(tmp_path: Path) -> None:
    """Issue 11 row 13: the longest name that fits works, one byte more is a clean error."""
    limit = name_max(tmp_path) - PARTIAL_EXTRA
    fits = tmp_path / ("a" * (limit - 5) + ".mcap")
    _write(fits)
    assert read_log(fits).steps == 3
    for size in (limit + 1, 250 + 5, 300):
        long = tmp_path / ("b" * (size - 5) + ".mcap")
        with pytest.raises(OutputPathError, match=f"at most {limit} fit"):
            RunLogWriter(long, make_info())
        result = invoke("run", PAPER, "--out", long, "--steps", "2")
        assert_user_error(result, "file name is", "choose a shorter name")
    assert sorted(p.name for p in tmp_path.iterdir()) == [fits.name]


@pytest.mark.parametrize("command", ["inspect", "plot"])
def test_readers_report_long_paths(tmp_path: Path, command: str) -> None:
    long = tmp_path / ("c" * 300 + ".mcap")
    assert_user_error(invoke(command, long), "File name too long", long.name[:50])
    deep = tmp_path.joinpath(*["d" * 200] * 25, "r.mcap")  # a path longer than PATH_MAX
    result = invoke(command, deep)
    assert result.exit_code == 2 and "Traceback" not in result.output


def test_plot_reports_an_output_directory_name_too_long(tmp_path: Path) -> None:
    log = tmp_path / ("e" * 250 + ".mcap")  # 255 bytes: LOG-STEM-plots/ would be 256
    _write(tmp_path / "r.mcap").rename(log)
    result = invoke("plot", log)
    assert_user_error(result, "cannot")
    assert sorted(p.name for p in tmp_path.iterdir()) == [log.name]


# -- disk full -----------------------------------------------------------------------------


class _FullDisk:
    """A file that accepts ``room`` bytes, then fails every write with ENOSPC."""

    def __init__(self, raw, room: int) -> None:
        self._raw = raw
        self.room = room

    def write(self, data) -> int:
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(data)
        return self._raw.write(data)

    def __getattr__(self, name: str):
        return getattr(self._raw, name)


def _full_disk(monkeypatch, room: int) -> None:
    real = os.fdopen
    monkeypatch.setattr(log_writer.os, "fdopen", lambda *a, **k: _FullDisk(real(*a, **k), room))


def test_disk_full_while_steps_are_written_keeps_the_partial(tmp_path, monkeypatch) -> None:
    _full_disk(monkeypatch, 40_000)
    path = tmp_path / "r.mcap"
    info = make_info(2000)
    w = RunLogWriter(path, info)
    with pytest.raises(LogWriteError, match="No space left on device") as caught:
        for k in range(2000):
            w.write_step(make_step(k, info))
    assert w.closed and caught.value.kept == partial_path(path)
    assert "is kept" in str(caught.value) and str(partial_path(path)) in str(caught.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == [partial_path(path).name]
    assert read_log(partial_path(path)).steps > 0  # what reached the disk is readable
    w.__exit__(None, None, None)  # a closed writer's context exit does nothing more


def test_disk_full_at_the_start_keeps_nothing(tmp_path, monkeypatch) -> None:
    _full_disk(monkeypatch, 100)
    with pytest.raises(LogWriteError, match="nothing was kept") as caught:
        RunLogWriter(tmp_path / "r.mcap", make_info())
    assert caught.value.kept is None
    assert list(tmp_path.iterdir()) == []


def test_disk_full_while_finishing(tmp_path, monkeypatch) -> None:
    path = tmp_path / "r.mcap"
    info = make_info(3)
    _full_disk(monkeypatch, 10**9)
    w = RunLogWriter(path, info)
    for k in range(3):
        w.write_step(make_step(k, info))
    w._file.room = 0  # the disk fills up before the index is written
    with pytest.raises(LogWriteError, match="cannot finish"):
        w.close(RunSummary("completed", 3))
    assert not path.exists() and partial_path(path).exists()


def _limit_file_size(limit: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes then fail with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.skipif(not hasattr(resource, "RLIMIT_FSIZE"), reason="no file-size limit")
@pytest.mark.parametrize(("limit", "kept"), [(60_000, True), (2_000, False)])
def test_run_on_a_full_disk_exits_5(tmp_path: Path, limit: int, kept: bool) -> None:
    """Issue 11 row 10, through the command line of a real process: a file-size limit makes
    the log's writes fail as a full disk does. One error line, exit 5, no traceback; the
    partial log kept when it holds steps, else removed; no other file."""
    out = tmp_path / "r.mcap"
    result = subprocess.run(
        [sys.executable, "-m", "formcli", "run", str(PAPER), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        preexec_fn=_limit_file_size(limit),
    )
    assert result.returncode == LOG_WRITE_FAILED, result.stderr
    assert "Traceback" not in result.stderr
    assert "cannot" in result.stderr and str(out) in result.stderr
    assert not out.exists()
    names = sorted(p.name for p in tmp_path.iterdir())
    if kept:
        assert names == [partial_path(out).name] and "is kept" in result.stderr
        assert read_log(partial_path(out)).steps > 0
    else:
        assert names == [] and "nothing was kept" in result.stderr


# -- compare --out-dir ---------------------------------------------------------------------


def test_compare_out_dir_follows_the_rules_of_run(tmp_path: Path) -> None:
    """Issue 11 row 20: a partial log in --out-dir is not replaced without --force."""
    partial = tmp_path / ".paper-sdn.mcap.partial"
    partial.write_bytes(b"left by a killed run")
    args = ("compare", PAPER, "--solvers", "sdn", "--steps", "2", "--out-dir", tmp_path)
    assert_user_error(invoke(*args), "unfinished log", str(partial))
    assert partial.read_bytes() == b"left by a killed run"
    assert sorted(p.name for p in tmp_path.iterdir()) == [partial.name]
    link = tmp_path / "paper-sdn.mcap"
    partial.unlink()
    link.symlink_to("elsewhere.mcap")
    assert_user_error(invoke(*args, "--force"), "symbolic link")
    assert not (tmp_path / "elsewhere.mcap").exists()


def test_the_api_follows_the_rules_of_run(tmp_path: Path) -> None:
    """``formcli.api.run(log=...)`` uses the same check: no writing through a link, names
    that fit, a locked log refused."""
    from formcli import api
    from formcli.errors import UserError

    precious = tmp_path / "precious.txt"
    precious.write_text("precious")
    link = tmp_path / "link.mcap"
    link.symlink_to(precious.name)
    with pytest.raises(UserError, match="symbolic link"):
        api.run(PAPER, steps=2, log=link, force=True)
    assert precious.read_text() == "precious" and link.is_symlink()
    with pytest.raises(UserError, match="choose a shorter name"):
        api.run(PAPER, steps=2, log=tmp_path / ("f" * 250 + ".mcap"))
    partial_path(tmp_path / "r.mcap").write_bytes(b"left")
    with pytest.raises(UserError, match="force=True"):
        api.run(PAPER, steps=2, log=tmp_path / "r.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".r.mcap.partial",
        "link.mcap",
        "precious.txt",
    ]


# -- every writer: plot, compare's figure, sweeps (issue 24, "Writers other than the log") ---


def _victims(tmp_path: Path) -> tuple[Path, Path]:
    """A file outside the output directory, and where a dangling link would create one."""
    outside = tmp_path / "outside"
    outside.mkdir()
    precious = outside / "precious.png"
    precious.write_bytes(b"precious")
    return precious, outside / "created.png"


def _assert_victims_untouched(precious: Path, created: Path) -> None:
    assert precious.read_bytes() == b"precious"
    assert not created.exists()
    assert sorted(p.name for p in precious.parent.iterdir()) == ["precious.png"]


@pytest.mark.parametrize("force", [False, True])
def test_plot_never_writes_through_a_figure_link(tmp_path: Path, force: bool) -> None:
    """``plot LOG --out DIR`` with ``DIR/fig2_trajectories.png`` a link (to a file outside
    DIR, or dangling): exit 2 naming the link, nothing written, the link's target untouched."""
    from formcli.log.plot import FIGURES

    log = _write(tmp_path / "r.mcap", 5)
    precious, created = _victims(tmp_path)
    for name, target in (("link", precious), ("dangling", created)):
        out = tmp_path / f"figs-{name}-{force}"
        out.mkdir()
        (out / FIGURES[0]).symlink_to(target)
        result = invoke("plot", log, "--out", out, *(["--force"] if force else []))
        assert_user_error(result, "symbolic link", FIGURES[0])
        assert sorted(p.name for p in out.iterdir()) == [FIGURES[0]]  # no figure drawn
        _assert_victims_untouched(precious, created)


def test_plot_replaces_figures_only_with_force_and_never_one_being_written(
    tmp_path: Path,
) -> None:
    """The rules of ``run --out`` for each figure: an existing one needs ``--force``, one
    that another formcli process is writing (its ``.NAME.partial`` locked) is refused either
    way, and an output directory that is a link is refused."""
    from formcli.log.plot import FIGURES

    log = _write(tmp_path / "r.mcap", 5)
    out = tmp_path / "figs"
    assert invoke("plot", log, "--out", out).exit_code == 0
    drawn = {name: (out / name).read_bytes() for name in FIGURES}
    assert_user_error(invoke("plot", log, "--out", out), "exists", "--force")
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    for folder in (out, fresh):
        fd, partial = create_partial(folder / FIGURES[3], force=False)
        try:
            for extra in ((), ("--force",)) if folder == fresh else (("--force",),):
                result = invoke("plot", log, "--out", folder, *extra)
                assert_user_error(result, "another formcli run is writing this figure")
        finally:
            os.close(fd)
            partial.unlink()
    assert {name: (out / name).read_bytes() for name in FIGURES} == drawn
    assert list(fresh.iterdir()) == []
    assert invoke("plot", log, "--out", out, "--force").exit_code == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURES)
    linked = tmp_path / "linked-figs"
    linked.symlink_to(out)
    assert_user_error(invoke("plot", log, "--out", linked, "--force"), "symbolic link")


@pytest.mark.parametrize("force", [False, True])
def test_compare_never_writes_its_figure_through_a_link(tmp_path: Path, force: bool) -> None:
    """``compare --out-dir DIR`` with ``DIR/paper-compare.png`` a link or a dangling link:
    exit 2 before anything runs, with or without ``--force``."""
    precious, created = _victims(tmp_path)
    for name, target in (("link", precious), ("dangling", created)):
        out = tmp_path / f"out-{name}"
        out.mkdir()
        (out / "paper-compare.png").symlink_to(target)
        args = ("compare", PAPER, "--solvers", "sdn", "--steps", "2", "--out-dir", out)
        result = invoke(*args, *(["--force"] if force else []))
        if force:
            assert_user_error(result, "symbolic link", "paper-compare.png")
        else:
            assert_user_error(result, "paper-compare.png")
        assert sorted(p.name for p in out.iterdir()) == ["paper-compare.png"]
        _assert_victims_untouched(precious, created)


def test_compare_refuses_a_figure_being_written(tmp_path: Path) -> None:
    """A second writer of ``compare.png`` (its partial file locked): exit 2 with or without
    ``--force``, before anything runs."""
    out = tmp_path / "out"
    out.mkdir()
    fd, partial = create_partial(out / "paper-compare.png", force=False)
    try:
        args = ("compare", PAPER, "--solvers", "sdn", "--steps", "2", "--out-dir", out)
        for extra in ((), ("--force",)):
            assert_user_error(invoke(*args, *extra), "another formcli run is writing")
        assert sorted(p.name for p in out.iterdir()) == [partial.name]
    finally:
        os.close(fd)


@pytest.mark.parametrize("force", [False, True])
def test_layout_never_writes_through_a_link_nor_beside_a_second_writer(
    tmp_path: Path, force: bool
) -> None:
    """``layout --out FILE`` (issue 24, the layouts' writer): FILE a link to a file outside
    its directory or a dangling link: exit 2 naming the link, the target untouched and
    nothing created; FILE being written by another formcli process (its partial file
    locked): exit 2, nothing replaced."""
    precious, created = _victims(tmp_path)
    extra = ["--force"] if force else []
    for name, target in (("link", precious), ("dangling", created)):
        out = tmp_path / f"out-{name}"
        out.mkdir()
        (out / "layout.json").symlink_to(target)
        result = invoke("layout", PAPER, "--out", out / "layout.json", *extra)
        assert_user_error(result, "symbolic link", "layout.json")
        assert sorted(p.name for p in out.iterdir()) == ["layout.json"]
        _assert_victims_untouched(precious, created)
    busy = tmp_path / "busy"
    busy.mkdir()
    fd, partial = create_partial(busy / "layout.json", force=False)
    try:
        result = invoke("layout", PAPER, "--out", busy / "layout.json", *extra)
        assert_user_error(result, "another formcli run is writing this layout")
        assert sorted(p.name for p in busy.iterdir()) == [partial.name]
        assert partial.read_bytes() == b""
    finally:
        os.close(fd)


def test_an_output_named_as_another_run_s_partial_file_is_refused(tmp_path: Path) -> None:
    """Issue 25: run A writing ``a.mcap``, run B ``--out .a.mcap.partial --force``: B exited
    0 and A ended "was replaced while the run was written; the log is lost". Now B is exit 2
    with or without --force, and A's log is published whole."""
    info = make_info(2)
    first = RunLogWriter(tmp_path / "a.mcap", info)
    first.write_step(make_step(0, info))
    partial = partial_path(tmp_path / "a.mcap")
    for extra in ((), ("--force",)):
        result = invoke("run", PAPER, "--out", partial, "--steps", "2", *extra)
        assert_user_error(result, "unfinished file of", "never writes to another output's")
    with pytest.raises(OutputPathError, match="partial file"):
        RunLogWriter(partial, info, force=True)
    first.write_step(make_step(1, info))
    first.close(RunSummary("completed", 2))
    assert read_log(tmp_path / "a.mcap").steps == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]


def test_a_file_another_process_holds_locked_is_refused_as_a_target(tmp_path: Path) -> None:
    """An output path whose file another formcli process holds the lock of (a partial file
    renamed, say) is refused, with or without --force."""
    import fcntl

    held = tmp_path / "held.mcap"
    held.write_bytes(b"being written")
    fd = os.open(held, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        code = (
            "import sys; from pathlib import Path; from formcli.log.files import check_output\n"
            "try:\n    check_output(Path(sys.argv[1]), True)\n"
            "except OSError as exc:\n    print(type(exc).__name__, exc)\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code, str(held)], capture_output=True, text=True, timeout=60
        )
    finally:
        os.close(fd)
    assert done.stdout.startswith("OutputBusy"), done.stdout + done.stderr
    assert held.read_bytes() == b"being written"
