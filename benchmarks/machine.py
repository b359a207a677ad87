"""What the benchmarks print about the machine they ran on."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu() -> str:
    """The CPU's model name (Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> str:
    """``", load average 1.0 2.0 3.0"`` where the OS reports it, else ``""``."""
    try:
        return ", load average " + " ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return ""
