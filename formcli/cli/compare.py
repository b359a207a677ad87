"""``formcli compare SCENARIO``: the command line of :mod:`formcli.compare.comparison` (its
flags, the checks before anything runs, the output); the comparison itself, numpy, the loop and
matplotlib are imported when the command runs, so that ``formcli --help`` loads none of them."""

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from formcli import errors
from formcli.errors import SolverSetupError, UserError
from formcli.terminal.console import fail, printable, progress_bar, warn
from formcli.terminal.signals import StopSignals, interrupted

if TYPE_CHECKING:
    from formcli.scenario import Scenario


def compare_command(
    scenario_path: Annotated[Path, typer.Argument(metavar="SCENARIO", help="Scenario YAML file.")],
    solvers: Annotated[
        str,
        typer.Option("--solvers", help="Comma-separated solver names, e.g. sdn,osqp,proxsuite."),
    ] = "sdn,osqp",
    reference: Annotated[
        str, typer.Option("--reference", help="Solver that drives the same-QP loop.")
    ] = "osqp",
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out-dir",
            help="Write each closed-loop MCAP log and a PNG here (created; its parent must exist).",
        ),
    ] = None,
    steps: Annotated[
        int | None, typer.Option("--steps", min=1, help="Run only this many control steps.")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Overwrite existing files in --out-dir.")
    ] = False,
) -> None:
    """Compare QP solvers on the scenario's QPs: same QPs, then each solver's closed loop."""
    from formcli.compare.comparison import ABORTED, compare, plot, print_tables
    from formcli.log.epoch import run_epoch_ns
    from formcli.log.files import OutputPathError, check_output, output_dir
    from formcli.log.writer import LOG_WRITE_FAILED, LogWriteError
    from formcli.memory import keep_freed_memory
    from formcli.scenario import read_scenario
    from formcli.scenario.checks import steps_to_run
    from formcli.solvers.registry import ignored_plugins
    from formcli.terminal.console import err_console
    from formcli.terminal.warmup import KernelWarmup

    names = _names(solvers)
    if not names:
        raise fail("--solvers: give at least one solver name, e.g. --solvers sdn,osqp")
    try:
        file = read_scenario(scenario_path, check_solvers=True)  # as `run` checks it
        scenario, text = file.scenario, file.text
        total = steps_to_run(steps, scenario.simulation, scenario_path)
    except UserError as exc:
        raise fail(exc) from None
    for warning in ignored_plugins([*names, reference]):
        warn(warning)
    with KernelWarmup(err_console) as warmup:  # the SDN's and the model's kernels
        warmup.start()
        keep_freed_memory()  # as `run` does
        _check_solvers(names, reference, scenario, file)
        if "sdn" in {*names, reference}:
            from formcli.solvers.sdn import compile_kernel

            compile_kernel()  # (else at its first solve: untimed, but without the notice)
    logs = None
    if out_dir is not None:
        logs = {name: out_dir / f"{scenario_path.stem}-{name}.mcap" for name in names}
        png = _png_path(out_dir, scenario_path)
        existing = [str(p) for p in [*logs.values(), png] if os.path.lexists(p)]
        if existing and not force:
            raise fail(f"--out-dir: {', '.join(existing)} exist; pass --force to overwrite")
        try:  # the rules of every output (formcli.log_files): partial files, links, locks
            if os.path.lexists(out_dir):
                output_dir(out_dir, "--out-dir", "logs and the figure")
            for path in logs.values():
                check_output(path, force, "--out-dir")
            check_output(png, force, "--out-dir", "figure")
            run_epoch_ns()  # FORMCLI_EPOCH, checked before anything runs
        except (OutputPathError, UserError) as exc:
            raise fail(exc) from None
    with _CompareStop() as stop:
        try:
            if out_dir is not None:  # made under compare's own stop: a signal now is its
                try:
                    output_dir(out_dir, "--out-dir", "logs and the figure")
                except OutputPathError as exc:
                    raise fail(exc) from None
            with progress_bar() as progress:
                task = progress.add_task(
                    f"{printable(scenario.name)}: compare", total=total * (1 + len(names))
                )
                try:
                    results, times_ms = compare(
                        scenario,
                        names,
                        reference,
                        total,
                        logs,
                        text,
                        scenario_path,
                        lambda: (progress.advance(task), stop.check()),
                    )
                except LogWriteError as exc:
                    raise fail(exc, LOG_WRITE_FAILED) from None
                except OSError as exc:
                    raise fail(f"--out-dir {out_dir}: cannot write ({exc})") from None
                except ABORTED as exc:  # only the reference's run (view 1) stops the comparison
                    raise fail(f"--reference {reference}: its run stopped: {exc}", 3) from None
                except (
                    SolverSetupError
                ) as exc:  # e.g. the scenario's fallback solver cannot be made
                    raise fail(
                        str(file.error(exc.loc, exc.message)) if exc.loc else exc.message
                    ) from None
            stop.check()  # (one that came as the last log was finalised)
            if out_dir is not None:
                try:
                    results["plot"] = str(
                        plot(results, times_ms, _png_path(out_dir, scenario_path), force)
                    )
                except OutputPathError as exc:  # (made meanwhile) the logs are written: say so
                    raise fail(f"{exc}; the logs are in {out_dir}") from None
        except BaseException as exc:  # SIGINT, SIGTERM (a solver's own Ctrl-C handling too)
            if not interrupted(exc):
                raise
            kept = f"; the logs written so far in {out_dir} are finalised" if out_dir else ""
            raise fail(
                f"compare stopped by {stop.name or 'SIGINT'}; no results{kept}",
                stop.exit_code or 130,
            ) from None
    if as_json:
        import json

        typer.echo(json.dumps(_finite(results), indent=2, allow_nan=False))
    else:
        print_tables(results)


class _CompareStop(StopSignals):
    """SIGINT and SIGTERM during ``compare``: the first stops at once (``KeyboardInterrupt``;
    the closed loops' logs are finalised as interrupted), exit 128 + the signal number;
    further signals are ignored while it exits. A comparison is not worth a step's end, but
    a log being created or written is: the stop then comes at the next step (:meth:`check`),
    so that the log is finalised whole and no partial file is left. A stop raised where
    CPython swallows exceptions (a weakref callback of the import machinery) is raised again
    at the next step: the comparison never runs on to exit 0 after a signal."""

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            return
        self.signum = signum
        from formcli.log.writer import writing

        if not writing():  # (a log being created or written: raised by check() after it)
            self._raise()

    def check(self) -> None:
        """Raise the stop, if a signal came: one that came while a log was written, or one
        raised and swallowed (the comparison went on, so it was not delivered)."""
        if self.signum is not None:
            self._raise()

    def _raise(self) -> None:
        raise KeyboardInterrupt

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        self._restore(ignore=self.signum is not None)


def _options_loc(scenario: "Scenario", name: str) -> tuple | None:
    """Where ``solver_options(scenario, name)`` come from in the file (None: no options)."""
    return ("solver", "options") if name == scenario.solver.name else None


def _check_solvers(names: list[str], reference: str, scenario: "Scenario", file: Any) -> None:
    """Fail (exit 2) unless every solver of ``--solvers`` and ``--reference`` can be made and
    solves a one-variable QP with its options, as the runs will take them (options the
    backend rejects, a plugin whose constructor or solve raises)."""
    from formcli.compare.comparison import solver_options
    from formcli.solvers.registry import check_solver, registered_solvers

    for flag, checked in (("--solvers", names), ("--reference", [reference])):
        for name in checked:
            if name not in registered_solvers():
                raise fail(f"{flag}: {errors.unknown_solver(name, registered_solvers())}")
            try:
                options = solver_options(scenario, name)
                check_solver(name, options, None, _options_loc(scenario, name))
            except SolverSetupError as exc:
                where = exc.message if exc.loc is None else str(file.error(exc.loc, exc.message))
                raise fail(f"{flag}: {where}") from None


def _names(text: str) -> list[str]:
    names: list[str] = []
    for name in (part.strip() for part in text.split(",")):
        if name and name not in names:
            names.append(name)
    return names


def _png_path(out_dir: Path, scenario_path: Path) -> Path:
    return out_dir / f"{scenario_path.stem}-compare.png"


def _finite(value: Any) -> Any:
    """``value`` with non-finite floats as None (JSON has no inf or NaN)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
