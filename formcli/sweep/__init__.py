"""``formcli sweep``: many runs of one scenario (grids and random samples of its fields) on
Dask distributed, with one results row per case in Parquet, and their plots.

Modules: :mod:`.paths` (dotted paths into a scenario), :mod:`.spec` (sweep files and their
cases), :mod:`.case` (one case, run by a worker), :mod:`.results` (the Parquet file),
:mod:`.runner` (the Dask client), :mod:`.worker_signals` (the local workers ignore SIGINT),
:mod:`.plot` (figures of a sweep directory); the command is
:mod:`formcli.cli.sweep`. The package itself says what a sweep directory holds (``formcli
sweep --out DIR``), without importing anything heavy: ``formcli plot`` asks it whether a
directory is a sweep's.

May import: the scenario, the loop, the terminal and the log (:mod:`formcli.log.recording`
writes a case's log), never the CLI.
"""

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
