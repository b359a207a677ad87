"""Running a probe in a fresh interpreter: what a process imports or prints on its own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from paths import ROOT


def run_probe(code: str, out: Path, *args: str, env: dict[str, str] | None = None) -> dict:
    """Run ``python -c code out args...`` from the repository root (with only ``env`` as its
    environment, when given) and return the JSON the probe wrote to ``out``."""
    done = subprocess.run(
        [sys.executable, "-c", code, str(out), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return json.loads(out.read_text())
