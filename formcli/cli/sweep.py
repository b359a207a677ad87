"""``formcli sweep SWEEP.yaml --out DIR``: every case of a sweep file on Dask, rows in Parquet.

Exit codes: 0 the sweep ran (cases that aborted or raised are rows with their status); 2 bad
input (nothing run, nothing written: an invalid sweep file, base scenario or case, an
existing DIR without ``--resume`` or ``--force``, a results file whose rows are not the
sweep's, a link in DIR, another sweep writing DIR, an unreachable scheduler); 130 / 143
stopped by SIGINT / SIGTERM, every finished row kept (``--resume`` runs the rest).

DIR's files are written under the rules of every output (:mod:`formcli.log_files`): never
through a link, each to ``.NAME.partial`` first, then renamed; the sweep holds a lock on DIR
itself from the moment it writes there to its end, so a second sweep on DIR refuses.
"""

import contextlib
import os
import shutil
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from formcli.errors import UserError, counted
from formcli.sweep import LOGS, RESULTS, SWEEP_COPY
from formcli.terminal.console import fail, printable, require_parent, require_writable, warn
from formcli.terminal.signals import StopSignals, interrupted

# The sweep's machinery (the scenario models, the closed loop, pyarrow, distributed) is
# imported when a sweep runs, not by every formcli command.
if TYPE_CHECKING:
    import pyarrow as pa

    from formcli.sweep.runner import SweepOutcome
    from formcli.sweep.spec import Sweep


OUTPUT_FAILED = 5
"""Exit code when rows could not be stored (the others are in DIR/results.parquet), as
``formcli run``'s when its log cannot be written."""

QUANTILES = (0.0, 0.1, 0.5, 0.9, 1.0)
_NUMBER_WIDTH = 9  # characters of a quantile printed with 4 significant digits (0.0001265)


def wrap_name(name: str, width: int) -> str:
    """``name`` in lines of at most ``width`` characters, broken after underscores (a part
    longer than ``width`` stays whole on its line)."""
    lines: list[str] = []
    for part in name.split("_"):
        piece = part if not lines else f"_{part}"
        if lines and len(lines[-1]) + len(piece) <= width:
            lines[-1] += piece
        else:
            lines.append(piece if not lines else part)
            if len(lines) > 1:
                lines[-2] += "_"
    return "\n".join(lines)


#: Columns of a case that are not metrics with quantiles in the summary.
_NOT_QUANTILES = ("status", "message", "formation_reached")


def sweep_command(
    sweep_path: Annotated[Path, typer.Argument(metavar="SWEEP", help="Sweep file (YAML).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Directory of the results.")],
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            metavar="ADDRESS",
            help="Dask scheduler to use (tcp://HOST:PORT).",
            show_default="a local cluster",
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=1,
            help="Worker processes of the local cluster.",
            show_default="the number of cores",
        ),
    ] = None,
    oversubscribe: Annotated[
        bool,
        typer.Option(
            "--oversubscribe",
            help="Allow --workers above the number of cores (each worker is a process).",
        ),
    ] = False,
    resume: Annotated[
        bool, typer.Option("--resume", help="Run only the cases missing from DIR's results.")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Replace the results of an existing DIR.")
    ] = False,
    logs: Annotated[
        str,
        typer.Option(
            "--logs", metavar="none|failed|all", help="Which cases keep an MCAP log in DIR/logs."
        ),
    ] = "none",
) -> None:
    """Run every case of a sweep file (grid and samples of a scenario) on Dask distributed.

    Writes DIR/results.parquet (one row per case, as cases finish), DIR/sweep.yaml and, per
    --logs, DIR/logs/case-NNNN.mcap; prints a summary table.
    """
    from formcli.log.files import OutputPathError
    from formcli.sweep.results import ResultsError, read_results
    from formcli.sweep.runner import check_scheduler_address, connect, run_sweep
    from formcli.sweep.spec import read_sweep
    from formcli.terminal.console import err_console
    from formcli.terminal.warmup import usable_cores

    if logs not in ("none", "failed", "all"):
        raise fail(f"--logs {logs}: expected none, failed or all")
    if scheduler is not None and workers is not None:
        raise fail(
            "--workers sets the size of the local cluster; with --scheduler the cluster's own "
            "workers run the cases: give one of the two"
        )
    if scheduler is not None:
        try:
            check_scheduler_address(scheduler)
        except UserError as exc:
            raise fail(exc) from None
    cores = usable_cores()
    if workers is not None and workers > cores and not oversubscribe:
        raise fail(
            f"--workers {workers}: this machine has {counted(cores, 'core')}; each worker is a "
            f"process of its own (about 100 MB), so more workers than cores only share them. "
            f"Give --workers {cores} or less, or add --oversubscribe to start {workers} anyway"
        )
    if resume and force:
        raise fail("--resume keeps DIR's results and --force replaces them: give one of the two")
    try:
        sweep = read_sweep(sweep_path)
    except UserError as exc:
        raise fail(exc) from None
    done = _check_out(out, sweep, resume, force)
    if resume and all(c.index in done for c in sweep.cases):
        # nothing left to run: no cluster is started (that alone took 4.6 s)
        from formcli.sweep.runner import SweepOutcome

        print_summary(read_results(out), SweepOutcome(skipped=len(done)), out)
        return
    with _StopSignals() as stop:
        try:
            with connect(scheduler, workers) as client, _locked(out):
                todo = _prepare(out, sweep, resume, force)
                outcome = run_sweep(
                    client,
                    sweep,
                    out,
                    todo,
                    resume=resume,
                    logs=logs,  # type: ignore[arg-type]
                    stopped=lambda: stop.signum is not None,
                )
        except (UserError, OutputPathError) as exc:
            raise fail(exc) from None
        except ResultsError as exc:  # rows that could not be stored; the others are kept
            raise fail(exc, OUTPUT_FAILED) from None
        except BaseException as exc:  # a second signal (also wrapped by another error)
            if not interrupted(exc):
                raise
            raise fail(
                f"stopped at once by a second signal; the finished rows are in {out / RESULTS}",
                stop.exit_code or 130,
            ) from None
    for line in outcome.unkept_logs:
        warn(line)
    print_summary(read_results(out), outcome, out)
    if outcome.interrupted:
        err_console.print(
            f"sweep stopped by {stop.name or 'a signal'}: {counted(outcome.ran, 'case')} run now; "
            f"`formcli sweep {printable(sweep_path)} --out {printable(out)} --resume` runs "
            "the rest",
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(stop.exit_code or 130)


class _StopSignals(StopSignals):
    """SIGINT and SIGTERM during a sweep: the first asks it to stop (``signum`` is set: no
    case is submitted any more, the finished rows are kept); a second one stops at once
    (``KeyboardInterrupt``)."""


def _check_out(
    out: Path, sweep: "Sweep", resume: bool, force: bool, held: bool = False
) -> set[int]:
    """DIR can hold the results (checked before the cluster starts, and again under DIR's
    lock); returns the cases it holds already with ``resume``.

    Refused (exit 2): DIR a file or a link, a missing parent, a non-empty DIR without
    ``--resume`` or ``--force``, another sweep holding DIR's lock, a link among DIR's
    files (with ``--force`` a link at ``DIR/logs`` is removed itself), an output file being
    written by another formcli process, and with ``--resume`` a results file whose rows are
    not the sweep's cases exactly once. ``held``: this process holds DIR's lock."""
    from formcli.log.files import OutputPathError, check_output, dir_is_locked
    from formcli.sweep.results import ResultsError, finished_cases

    require_parent("--out", out)
    if os.path.islink(out):
        raise fail(
            f"--out {out} is a symbolic link; formcli never writes through links: give the "
            "directory itself"
        )
    if out.exists() and not out.is_dir():
        raise fail(f"--out {out} is a file; give a directory for the sweep's results")
    require_writable("--out", out, out if out.is_dir() else out.expanduser().absolute().parent)
    if not out.is_dir():
        return set()
    if not held and dir_is_locked(out):
        raise fail(
            f"--out {out}: another formcli sweep is writing this directory now; wait for it to "
            "finish or choose another --out"
        )
    if any(out.iterdir()) and not (resume or force):
        raise fail(
            f"--out {out} exists and is not empty; pass --resume to run the cases missing "
            "from its results, --force to replace them, or choose another --out"
        )
    try:
        for name in (RESULTS, SWEEP_COPY):
            check_output(out / name, True, "--out", "sweep file")
        _check_logs(out / LOGS, force)
        if not resume:
            return set()
        return finished_cases(out, sweep)
    except (ResultsError, OutputPathError) as exc:
        raise fail(exc) from None


def _check_logs(logs: Path, force: bool) -> None:
    """``DIR/logs`` is a directory, never a link (even with ``force``, as every output's
    target), whose entries are no links (with ``force`` it is replaced whole: links inside
    are removed, never followed).

    Raises
    ------
    OutputPathError
        A link, not a directory, or links inside without ``force``.
    """
    from formcli.log.files import OutputPathError

    try:
        mode = os.lstat(logs).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISLNK(mode):
        raise OutputPathError(
            f"--out: {logs} is a symbolic link; formcli never writes through links, with or "
            "without --force: remove the link"
        )
    if not stat.S_ISDIR(mode):
        raise OutputPathError(f"--out: {logs} is not a directory; remove it")
    if force:
        return
    links = sorted(e.name for e in os.scandir(logs) if e.is_symlink())
    if links:
        raise OutputPathError(
            f"--out: {logs} holds symbolic links ({', '.join(links[:5])}); formcli never "
            "writes through links: remove them, or pass --force to replace the logs"
        )


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[int]:
    """DIR, created if missing (never through a link), locked for this sweep while the block
    runs (:func:`formcli.log_files.lock_dir`)."""
    from formcli.log.files import lock_dir, output_dir

    output_dir(out, "--out", "sweep's results")
    fd = lock_dir(out, "--out", "sweep")
    try:
        yield fd
    finally:
        os.close(fd)


def _prepare(out: Path, sweep: "Sweep", resume: bool, force: bool) -> list[int]:
    """DIR's checks again under its lock, then DIR made ready (once the cluster is up:
    nothing is written before); returns the cases to run. An existing DIR's results are
    replaced only with ``force``; a link there is removed itself, never followed."""
    from formcli.log.files import write_output

    done = _check_out(out, sweep, resume, force, held=True)
    if force:
        for name in (RESULTS, f".{RESULTS}.partial", SWEEP_COPY):
            (out / name).unlink(missing_ok=True)  # (checked: no links, none being written)
        if (out / LOGS).is_dir():
            shutil.rmtree(out / LOGS)  # (not a link; links inside are removed, not followed)
    write_output(out / SWEEP_COPY, sweep.text.encode("utf-8"), True, "--out", "sweep file")
    return [c.index for c in sweep.cases if c.index not in done]


def print_summary(table: "pa.Table", outcome: "SweepOutcome", out: Path) -> None:
    """Counts by status, the share of completed cases that formed, metric quantiles."""
    import numpy as np
    from rich.table import Table

    from formcli.sweep.case import METRIC_COLUMNS
    from formcli.terminal.console import console

    statuses = table.column("status").to_pylist()
    counts = Table(title=counted(table.num_rows, "case"))
    counts.add_column("status")
    counts.add_column("cases", justify="right")
    for status in sorted(set(statuses)):
        counts.add_row(status, str(statuses.count(status)))
    console.print(counts)
    reached = table.column("formation_reached").to_pylist()
    completed = [r for r, s in zip(reached, statuses, strict=True) if s == "completed"]
    formed = sum(bool(r) for r in completed)
    if completed:
        console.print(
            f"formation reached: {formed} of {len(completed)} completed cases "
            f"({100 * formed / len(completed):.1f} %)",
            highlight=False,
        )
    quantiles = Table(title="metrics over completed cases")
    names = [c for c in METRIC_COLUMNS if c not in _NOT_QUANTILES]
    # the metric names are never cut (solve_time_ms_median and _p99 must stay apart): at a
    # narrow width they wrap at their underscores
    room = console.width - len(QUANTILES) * (_NUMBER_WIDTH + 3) - 4
    quantiles.add_column("metric", no_wrap=True)
    for q in QUANTILES:
        quantiles.add_column(
            {0.0: "min", 1.0: "max"}.get(q, f"p{round(q * 100)}"), justify="right", no_wrap=True
        )
    mask = np.array([s == "completed" for s in statuses], dtype=bool)
    for name in names:
        values = np.array(table.column(name).to_pylist(), dtype=object)[mask]
        numbers = np.array([v for v in values if v is not None], dtype=float)
        label = wrap_name(name, max(room, 12))
        if numbers.size == 0:
            quantiles.add_row(label, *["-"] * len(QUANTILES))
            continue
        quantiles.add_row(label, *(f"{v:.4g}" for v in np.quantile(numbers, QUANTILES)))
    console.print(quantiles)
    if outcome.ran == 0 and outcome.skipped and not outcome.workers:  # --resume, all done
        done = counted(outcome.skipped, "case")
        ran = f"ran 0 cases: all {done} already done, no cluster started"
    else:
        ran = (
            f"ran {counted(outcome.ran, 'case')} in {outcome.elapsed_s:.1f} s on "
            f"{counted(outcome.workers, 'worker')}"
            + (f" ({outcome.skipped} already done)" if outcome.skipped else "")
        )
    console.print(f"{ran}; results: {printable(out / RESULTS)}", highlight=False)
