"""formcli.memory: glibc's thresholds raised once, the user's own settings left alone, and a
step's large arrays reused without page faults."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import formcli.memory as memory

GLIBC = hasattr(os, "confstr") and sys.platform.startswith("linux")
try:
    os.confstr("CS_GNU_LIBC_VERSION")
except (AttributeError, ValueError, OSError):
    GLIBC = False


def _in_child(code: str, **env: str) -> str:
    """What ``code`` prints, run in a fresh interpreter (the thresholds are per process)."""
    clean = {k: v for k, v in os.environ.items() if k not in memory._GLIBC_ENV}
    done = subprocess.run(
        [sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt only")
def test_the_thresholds_are_set_once_and_the_answer_kept() -> None:
    out = _in_child("from formcli.memory import keep_freed_memory as k; print(k(), k(), k(1, 1))")
    assert out == "True True True"


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt only")
@pytest.mark.parametrize("name", ["MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"])
def test_the_users_own_glibc_settings_are_left_alone(name: str) -> None:
    code = "from formcli.memory import keep_freed_memory as k; print(k())"
    assert _in_child(code, **{name: "131072"}) == "False"


def test_not_glibc_sets_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_glibc(name: str) -> str:
        raise ValueError(name)

    monkeypatch.setattr(memory.os, "confstr", no_glibc)
    assert memory._set(memory.MMAP_THRESHOLD, memory.TRIM_THRESHOLD) is False


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt only")
def test_arrays_made_and_freed_again_fault_no_pages_once_kept() -> None:
    # 8 MB arrays made, filled and freed 30 times: with glibc's defaults the dynamic
    # threshold may or may not already keep them, so only the kept case is asserted, far
    # from its threshold (a fresh mapping each time would fault 2,000 pages of 4 KiB)
    code = (
        "import resource, numpy as np\n"
        "from formcli.memory import keep_freed_memory\n"
        "assert keep_freed_memory()\n"
        "def step():\n"
        "    a = np.empty(2**20); a.fill(1.0); b = np.empty(2**20); b.fill(2.0)\n"
        "step()\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
        "for _ in range(30):\n"
        "    step()\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n"
    )
    assert int(_in_child(code)) < 200
