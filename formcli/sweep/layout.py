"""What a sweep directory holds (``formcli sweep --out DIR``)."""

from __future__ import annotations

from pathlib import Path

RESULTS = "results.parquet"
"""One row per case (:mod:`formcli.sweep.results`)."""
SWEEP_COPY = "sweep.yaml"
"""The sweep file as run."""
LOGS = "logs"
"""``logs/case-NNNN.mcap``: the runs' MCAP logs, per ``--logs``."""


def log_path(directory: Path, index: int) -> Path:
    """The log of case ``index`` in the sweep directory."""
    return directory / LOGS / f"case-{index:04d}.mcap"


def is_sweep_dir(path: Path) -> bool:
    """A directory with a results file: what ``formcli plot`` draws as a sweep."""
    return path.is_dir() and (path / RESULTS).is_file()
