"""formcli.scenario.text_input: regular files only, read with a bound (issue 11, row 4)."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from formcli.scenario.text_input import InputFileError, read_text


def test_reads_a_regular_file(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("name: é\n", encoding="utf-8")
    assert read_text(path) == "name: é\n"


def test_a_file_at_the_limit_is_read_and_one_byte_more_is_refused(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_bytes(b"#" * 100)
    assert len(read_text(path, limit=100)) == 100
    path.write_bytes(b"#" * 101)
    with pytest.raises(InputFileError, match="larger than 100 bytes"):
        read_text(path, limit=100)


def test_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_text(tmp_path / "none.yaml")


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_a_device_is_refused_without_reading_it():
    with pytest.raises(InputFileError, match="character device, not a regular file"):
        read_text("/dev/zero")


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(InputFileError, match="a directory"):
        read_text(tmp_path)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    outcome: list[BaseException] = []

    def attempt() -> None:
        try:
            read_text(fifo)
        except BaseException as exc:  # noqa: BLE001 - reported to the test's thread
            outcome.append(exc)

    thread = threading.Thread(target=attempt, daemon=True)
    thread.start()
    thread.join(10)
    if thread.is_alive():  # unblock the thread's open() before failing
        with open(fifo, "w"):
            pass
        pytest.fail("read_text blocked on a FIFO")
    assert len(outcome) == 1 and isinstance(outcome[0], InputFileError)
    assert "FIFO" in str(outcome[0])


def test_not_utf8_names_the_byte(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_bytes(b"name: \xff\n")
    with pytest.raises(InputFileError, match=r"not UTF-8 text \(byte 0xff at offset 6\)"):
        read_text(path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads everything")
def test_unreadable_file_is_refused(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("a: 1\n")
    path.chmod(0)
    with pytest.raises(InputFileError, match="cannot be opened"):
        read_text(path)
