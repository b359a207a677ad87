"""The ``formcli`` command line: run scenarios, inspect logs, print the scenario schema.

Every error a user can fix (missing file, bad YAML, failed validation, unknown solver, an
output file that exists) is printed as one paragraph on stderr with exit code 2, no traceback.
A run that stops early exits 3 (aborted: a QP not solved under ``on_failure: abort``, or a
non-finite number), 130 (SIGINT) or 143 (SIGTERM), with its log finalised; 5 when the log
cannot be written (disk full, file-size limit, I/O error).
"""

import contextlib
import inspect as inspect_module
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from typer.core import TyperCommand, TyperGroup

import formcli.cli.compare as compare_command
import formcli.cli.layout as layout_command
import formcli.cli.plot as plot_command
import formcli.cli.solvers as solvers_command
from formcli.cli.rich_help import import_rich_utils
from formcli.cli.sweep import sweep_command
from formcli.errors import RunAborted, SolverSetupError, UserError, counted, unknown_solver
from formcli.terminal.console import fail, fit_width, printable, progress_bar, warn
from formcli.terminal.signals import StopSignals, interrupted

# Each command imports what it needs when it runs (the loop pulls in numba, the log mcap and
# protobuf, the scenario pydantic, the consoles and tables rich.console): `formcli --help`
# and the light commands start quickly. The command modules have no `from __future__ import
# annotations`: typer reads every command's annotations at each start, and as strings it
# compiles and evaluates each of them (about 4 ms); names imported only for type checking
# are quoted.
if TYPE_CHECKING:
    from formcli.log.live import LiveServer
    from formcli.log.recording import RunRecorder
    from formcli.log.writer import RunLogWriter
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.terminal.warmup import KernelWarmup


class _FlagsOff:
    """typer's own flags (``--help``, ``--install-completion``, ``--show-completion``)
    default to False instead of None. typer coerces a None through a pydantic adapter for
    every command it runs, which imports pydantic (about 0.1 s) even for ``formcli solvers``;
    a bool is taken as it is. For a flag, False and None both mean "not given"."""

    _TYPER_FLAGS = frozenset({"help", "install_completion", "show_completion"})

    def get_params(self, ctx: typer.Context) -> list:
        params = super().get_params(ctx)  # type: ignore[misc]
        for param in params:
            if param.name in self._TYPER_FLAGS and param.default is None:
                param.default = False
        return params


class _PlainHelp:
    """Help that reads like the command line: an on/off flag has no value, so no ``<bool>``
    after it (``--force``, not ``--force <bool>``: ``--force true`` is refused), and a
    required argument is its name in the usage line (``SCENARIO``, not ``{SCENARIO}``)."""

    def get_params(self, ctx: typer.Context) -> list:
        params = super().get_params(ctx)  # type: ignore[misc]
        for param in params:
            if getattr(param, "is_flag", False):
                param.display_type_rich = _no_type  # type: ignore[method-assign]
            elif param.param_type_name == "argument" and param.required:
                name = param.display_name_raw
                param._usage_display_name = lambda name=name: name  # type: ignore[attr-defined]
        return params


def _no_type(ctx: typer.Context) -> None:
    return None


class _LightHelp:
    """typer's rich help without importing markdown-it and pygments (about 30 ms of every
    ``--help``; formcli's help is in rich markup, not markdown): see ``rich_help.py``."""

    def format_help(self, ctx: typer.Context, formatter: object) -> None:
        import_rich_utils()
        super().format_help(ctx, formatter)  # type: ignore[misc]


class _Group(_FlagsOff, _PlainHelp, _LightHelp, TyperGroup):
    pass


class _Command(_FlagsOff, _PlainHelp, _LightHelp, TyperCommand):
    pass


app = typer.Typer(
    cls=_Group,
    add_completion=True,
    no_args_is_help=True,
    help="Model predictive control of leader-follower robot formations, solved by a "
    "simplified dual neural network.\n\nCommands in the order of use: check a scenario and "
    "run it, look at its log (inspect, plot, layout), compare solvers on it, sweep its fields; "
    "then the listings (solvers, schema).",
)


@app.callback()
def _every_command() -> None:
    # COLUMNS may be set after import (tests) or differ from the terminal's: read it per run
    fit_width()


def run(
    scenario_path: Annotated[Path, typer.Argument(metavar="SCENARIO", help="Scenario YAML file.")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="MCAP log to write (its directory must exist).",
            show_default="SCENARIO-SOLVER.mcap",
        ),
    ] = None,
    solver: Annotated[
        str | None, typer.Option("--solver", help="Solver name (overrides the scenario's).")
    ] = None,
    steps: Annotated[
        int | None, typer.Option("--steps", min=1, help="Run only this many control steps.")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing log.")] = False,
    live: Annotated[
        bool,
        typer.Option(
            "--live", help="Also serve the run over the Foxglove WebSocket protocol (127.0.0.1)."
        ),
    ] = False,
    live_port: Annotated[
        int, typer.Option("--live-port", min=0, max=65535, help="Port for --live (0: any free).")
    ] = 8765,
    live_speed: Annotated[
        float,
        typer.Option(
            "--live-speed",
            min=0.0,
            help="With --live: simulated s per wall s, 0.001 to 1000 (0: no pacing).",
        ),
    ] = 1.0,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Exit 4 when the run completes but the formation was not reached and held "
            "(formation.tolerance), or it was not safe (bodies overlapped, or a speed or "
            "turn-rate limit was exceeded: docs/SAFETY.md).",
        ),
    ] = False,
) -> None:
    """Close the formation loop over the scenario and log every step to MCAP.

    Exit codes: 0 completed; 2 bad input (nothing run); 3 aborted (a QP not solved under
    'on_failure: abort', or a non-finite number); 4 with --strict, completed but the
    formation not reached or the run not safe (a collision, a limit exceeded); 5 the log
    could not be written (disk full, file-size limit); 130 / 143 stopped by SIGINT /
    SIGTERM, the log finalised as "interrupted".
    """
    from formcli.log.epoch import run_epoch_ns
    from formcli.log.files import OutputPathError
    from formcli.log.reader import summarize_file
    from formcli.log.run_info import run_info
    from formcli.log.writer import LOG_WRITE_FAILED, LogWriteError, RunLogWriter, signals_held
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.memory import keep_freed_memory
    from formcli.safety import unsafe
    from formcli.scenario import read_scenario
    from formcli.scenario.checks import steps_to_run
    from formcli.scenario.limits import LIVE_SPEEDS
    from formcli.solvers import registered_solvers
    from formcli.solvers.registry import ignored_plugins
    from formcli.terminal.console import console, err_console
    from formcli.terminal.warmup import KernelWarmup

    if live_speed and not LIVE_SPEEDS[0] <= live_speed <= LIVE_SPEEDS[1]:
        raise fail(
            f"--live-speed {live_speed:g}: give 0 (no pacing) or a speed from "
            f"{LIVE_SPEEDS[0]:g} to {LIVE_SPEEDS[1]:g} simulated s per wall s"
        )
    with _StopSignals() as stop, KernelWarmup(err_console) as warmup:
        try:
            file = read_scenario(scenario_path, check_solvers=True, solver_override=solver)
        except UserError as exc:
            raise fail(exc) from None
        scenario = file.scenario
        if solver is not None and solver not in registered_solvers():
            raise fail(f"--solver {solver}: {unknown_solver(solver, registered_solvers())}")
        try:
            total = steps_to_run(steps, scenario.simulation, scenario_path)
        except UserError as exc:
            raise fail(exc) from None
        fallback = scenario.solver.fallback
        used = [solver or scenario.solver.name] + ([fallback.fallback] if fallback else [])
        for warning in ignored_plugins(used):
            warn(warning)
        for doubt in file.warnings():
            warn(doubt.format(scenario_path))
        if out is None:
            out = Path(f"{scenario_path.stem}-{solver or scenario.solver.name}.mcap")
        target = _check_output(out, scenario_path, force)
        warmup.start()  # the solver's kernels compile when it is made, the model's at step 1
        keep_freed_memory()  # (a step's large arrays reused, not page-faulted in again)
        try:
            loop = ClosedLoop(scenario, solver=solver)
        except SolverSetupError as exc:
            if exc.loc is None:
                raise fail(f"--solver {solver}: {exc.message}") from None
            raise fail(file.error(exc.loc, exc.message)) from None
        if stop.signum is not None:
            warmup.finish()
            raise fail(
                f"stopped by {stop.name} before the first step; no log was written",
                stop.exit_code,
            )
        info = run_info(scenario, file.text, scenario_path, loop, total)
        with contextlib.ExitStack() as stack:
            try:
                epoch_ns = run_epoch_ns()
            except UserError as exc:  # FORMCLI_EPOCH
                raise fail(exc) from None
            server = None
            if live:  # served before the log is created: a busy port leaves every file alone
                from formcli.log.live import LiveServer  # (the WebSocket server: only with --live)

                try:
                    server = stack.enter_context(
                        LiveServer(
                            info,
                            port=live_port,
                            speed=live_speed or None,
                            epoch_ns=epoch_ns,
                            stopped=lambda: stop.signum is not None,
                        )
                    )
                except RuntimeError as exc:
                    raise fail(
                        f"--live-port {live_port}: cannot serve the run ({exc}); nothing was "
                        "written"
                    ) from None
            with signals_held():  # a signal now is handled after: the partial file is kept
                try:
                    writer = RunLogWriter(target, info, force=force, epoch_ns=epoch_ns)
                except LogWriteError as exc:
                    raise fail(exc, LOG_WRITE_FAILED) from None
                except OutputPathError as exc:
                    raise fail(exc) from None
                except OSError as exc:
                    raise fail(f"--out {out}: cannot write the log ({exc})") from None
                stop.writer = writer
            if stop.signum is not None:  # it came while the log was created
                raise KeyboardInterrupt  # (stopped at once: the empty log is discarded)
            if server is not None:
                err_console.print(
                    f"live: Foxglove can connect to {server.url} (Open connection -> Foxglove "
                    "WebSocket)",
                    highlight=False,
                )
            outcome = _drive(loop, writer, total, stop, server, warmup)
        stop.after = True
        summary = summarize_file(target)
        # an abort's message is the error line below: the status line does not repeat it
        _print_summary(summary, out, message=outcome.code != 3)
        _print_policy(loop, summary)
        if warmup.report():
            console.print(warmup.report(), highlight=False)
    if outcome.code == 3:
        raise fail(
            f"run aborted: {outcome.message} The log {out} holds the run up to this step.", 3
        )
    if outcome.code:
        err_console.print(
            printable(f"{outcome.message}; the log {out} holds them"), highlight=False
        )
        raise typer.Exit(outcome.code)
    if strict and (not summary["formation"]["reached"] or unsafe(summary)):
        failed = []
        if not summary["formation"]["reached"]:
            failed.append("the formation was not reached and held (formation.tolerance)")
        if unsafe(summary):
            failed.append(_unsafe_reason(summary["safety"]))
        raise fail(f"--strict: {'; '.join(failed)}; the log {out} holds the run", STRICT_EXIT)


#: Exit code of ``run --strict`` when the run completed but the formation was not reached,
#: or the run was not safe (a collision, a speed or turn-rate limit exceeded).
STRICT_EXIT = 4


def _unsafe_reason(safety: dict) -> str:
    """Why ``--strict`` judges a run not safe, in words."""
    parts = []
    if safety["collisions"]:
        parts.append(f"bodies overlapped at {counted(safety['collisions'], 'step')}")
    over = safety["limit_violations"]
    for kind, what in (("speed", "a speed limit"), ("turn_rate", "a turn-rate limit")):
        if over.get(kind):
            parts.append(f"{what} was exceeded at {counted(over[kind], 'robot-step')}")
    return "the run was not safe: " + ", ".join(parts)


def validate(
    scenario_path: Annotated[Path, typer.Argument(metavar="SCENARIO", help="Scenario YAML file.")],
) -> None:
    """Check a scenario file without running it: one line OK (exit 0), or every problem (exit 2).

    A doubtful setting that is not an error (a dt coarse for the default controller) is a
    warning line on stderr before the OK.

    Checks the whole schema and its rules, that the solvers it names are installed and that
    they accept their options.
    """
    from formcli.scenario import read_scenario
    from formcli.solvers.registry import check_solver as probe_solver

    try:
        file = read_scenario(scenario_path, check_solvers=True)
        choice = file.scenario.solver
        probe_solver(choice.name, dict(choice.options), ("solver", "name"), ("solver", "options"))
        if choice.fallback is not None:
            where = ("solver", "on_failure")
            fallback = choice.fallback
            probe_solver(
                fallback.fallback, dict(fallback.options), (*where, "fallback"), (*where, "options")
            )
    except SolverSetupError as exc:
        raise fail(file.error(exc.loc, exc.message)) from None
    except UserError as exc:
        raise fail(exc) from None
    scenario = file.scenario
    sim = scenario.simulation
    for doubt in file.warnings():  # on stderr: doubtful, not wrong (exit 0)
        warn(doubt.format(scenario_path))
    typer.echo(
        f"OK: {printable(scenario_path)}: scenario '{printable(scenario.name)}', "
        f"{counted(len(scenario.robots), 'robot')} (root leader '{scenario.root}'), "
        f"{counted(sim.steps, 'step')} of {sim.dt:g} s, solver "
        f"{scenario.solver.name}, on_failure {scenario.solver.policy_name()}"
    )


class _StopSignals(StopSignals):
    """SIGINT and SIGTERM during ``run``.

    Before the first step is written (start-up, the kernels' compilation in the first step)
    and after the last (``after`` set) a signal stops at once; stopped before the first
    step, a run leaves no log. While steps run, the first asks the loop to stop at the end of the
    current step (``signum`` is set) and a second one stops at once (``KeyboardInterrupt``,
    but never while the log is written: then at the end of that step). Stopping at once
    still finalises an open log as "interrupted", and every stop says what was kept and
    where, with exit code 128 + the signal number."""

    def __init__(self) -> None:
        super().__init__()
        self.writer: RunLogWriter | None = None  # the log, once created
        self.recorder: RunRecorder | None = None  # its recorder, once steps run
        self.after = False
        self._finalising = False

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        try:
            if interrupted(exc):  # (also one that another error wrapped)
                self._finalising = True  # further signals are recorded, not raised
                message = self._stopped_at_once()
                raise fail(message, self.exit_code or 130) from None
        finally:
            # Ending because of a signal: ignore more while the process exits (a Python
            # handler would be reset to the default, which kills, at interpreter exit).
            self._restore(ignore=self.signum is not None)

    def _stopped_at_once(self) -> str:
        """Finalise the open log, if any; say what was kept and where."""
        from formcli.log.files import OutputPathError  # (imported by `run` already)
        from formcli.log.writer import LogWriteError
        from formcli.records import RunSummary

        name = self.name or "SIGINT"
        writer = self.writer
        if writer is not None and not writer.closed and writer.steps_written == 0:
            writer.discard()  # stopped while the first step (the kernels) was being made
        if writer is None or (writer.published is None and writer.steps_written == 0):
            return f"stopped by {name} before the first step; no log was written"
        if not writer.closed:
            try:
                message = f"stopped at once by {name}"
                if self.recorder is not None:
                    self.recorder.close("interrupted", message)
                else:
                    writer.close(RunSummary("interrupted", writer.steps_written, message))
            except (LogWriteError, OutputPathError) as exc:
                return f"stopped at once by {name}; {exc}"
        if writer.published is None:
            return f"stopped by {name}; no finished log was written"
        return (
            f"stopped by {name}; the log {writer.published} holds "
            f"{counted(writer.steps_written, 'step')} (finalised)"
        )

    def _handle(self, signum: int, frame: object) -> None:
        from formcli.log.writer import writing  # (imported by `run` already: a dictionary look-up)

        if self._finalising:
            self.signum = self.signum or signum
            return
        first = self.signum is None
        self.signum = self.signum or signum
        if self.writer is None and writing():  # the log is being created: stop right after
            return
        if self.writer is None or self.after:  # no log open: stop at once
            raise KeyboardInterrupt
        if self.writer.steps_written == 0 and not writing():  # still starting: at once
            raise KeyboardInterrupt
        if not first and not writing():  # in a step, not in its writing: stop at once
            raise KeyboardInterrupt


@dataclass(frozen=True)
class _Outcome:
    status: str
    message: str
    code: int


def _drive(
    loop: "ClosedLoop",
    writer: "RunLogWriter",
    total: int,
    stop: _StopSignals,
    live: "LiveServer | None" = None,
    warmup: "KernelWarmup | None" = None,
) -> _Outcome:
    """Run up to ``total`` steps into ``writer`` and finalise the log; stop between steps when
    a signal came (a second one stops at once: :class:`_StopSignals`). The first step
    (which compiles the model's kernels on a first run) is taken under ``warmup``'s spinner,
    the others under the progress bar."""
    from formcli.log.files import OutputPathError
    from formcli.log.recording import RunRecorder
    from formcli.log.writer import LOG_WRITE_FAILED, LogWriteError
    from formcli.records import RunSummary

    outcome = _Outcome("completed", "", 0)
    recorder = RunRecorder(loop, writer)
    stop.recorder = recorder

    def step() -> None:
        record = recorder.step()
        if live is not None:
            live.publish(record)

    try:
        done = 0
        if warmup is not None and total and stop.signum is None:
            try:
                step()
                done = 1
            finally:
                warmup.finish()
        with progress_bar() as progress:
            name = f"{printable(loop.scenario.name)} / {loop.solver_name}"
            task = progress.add_task(name, total=total, completed=done)
            for _ in range(done, total):
                if stop.signum is not None:
                    break
                step()
                progress.advance(task)
    except RunAborted as exc:
        recorder.aborted(exc)
        outcome = _Outcome("aborted", str(exc), exc.exit_code)
    except KeyboardInterrupt:
        raise  # _StopSignals finalises the log and says so
    except LogWriteError as exc:
        raise fail(exc, LOG_WRITE_FAILED) from None
    except BaseException as exc:  # a bug: keep what was logged, then let it surface
        if interrupted(exc):
            raise  # (an interrupt that another error wrapped: as above)
        writer.close(RunSummary("aborted", writer.steps_written, f"{type(exc).__name__}: {exc}"))
        raise
    if outcome.code == 0 and stop.signum is not None and writer.steps_written < total:
        done = writer.steps_written
        message = f"interrupted by {stop.name} after {done} of {counted(total, 'step')}"
        outcome = _Outcome("interrupted", message, stop.exit_code)
    try:
        recorder.close(outcome.status, outcome.message)
    except LogWriteError as exc:
        raise fail(exc, LOG_WRITE_FAILED) from None
    except OutputPathError as exc:
        raise fail(exc) from None
    return outcome


def _check_output(out: Path, scenario_path: Path, force: bool) -> Path:
    """The log's path (its directory resolved, the name kept: a link there is refused),
    checked before anything runs: its directory exists and is writable, and the rules of
    :func:`formcli.log.files.check_output` hold (name length, no link, not a directory, an
    existing log or ``.partial`` replaced only with ``force``, never one being written)."""
    from formcli.log.files import OutputPathError, check_name, check_output
    from formcli.terminal.console import require_parent, require_writable

    try:
        check_name(out)  # first: a name too long makes every other check fail
        target = out.expanduser()
        target = target.parent.resolve() / target.name
    except OutputPathError as exc:
        raise fail(exc) from None
    except (OSError, RuntimeError) as exc:
        raise fail(f"--out {out}: cannot resolve the path ({exc})") from None
    if target.is_dir():
        raise fail(f"--out {out} is a directory; give a file name such as {out / 'run.mcap'}")
    require_parent("--out", target)
    require_writable("--out", out, target.parent)
    if target == scenario_path.expanduser().resolve():
        raise fail(f"--out {out} is the scenario file itself; choose another log name")
    try:
        check_output(target, force)
    except OutputPathError as exc:
        raise fail(exc) from None
    return target


def _print_policy(loop: "ClosedLoop", summary: dict) -> None:
    """One line on the failure policy and what it did; one on soft output limits if used."""
    from formcli.terminal.console import console

    uses = loop.policy_uses
    failures = sum(loop.failures.values())
    if failures:
        statuses = ", ".join(f"{s} {n}" for s, n in sorted(loop.failures.items()))
        used = ", ".join(f"{p} {n}" for p, n in sorted(uses.items()))
        console.print(
            f"failure policy {loop.policy_name}: {counted(failures, 'QP')} not solved by "
            f"{loop.solver_name} ({statuses}); policy used: {used}",
            highlight=False,
        )
    else:
        console.print(
            f"failure policy {loop.policy_name}: not needed (every QP solved)", highlight=False
        )
    if loop.scenario.mpc.soft_output_limits is not None:
        console.print(
            f"soft output limits exceeded at {loop.slack_exceeded} robot-steps (largest slack "
            f"{loop.max_slack:.3g})",
            highlight=False,
        )


def inspect(
    log: Annotated[Path, typer.Argument(metavar="LOG", help="MCAP log written by `formcli run`.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarise a run log: ranges per robot, formation errors, solver statistics."""
    from formcli.log.reader import LogError, log_path_problem, summarize_file

    problem = log_path_problem(log)
    if problem is not None:
        raise fail(problem)
    try:
        summary = summarize_file(log)
    except LogError as exc:  # its message names the file
        hint = ""
        if log.suffix in (".yaml", ".yml"):
            hint = f"; it looks like a scenario: `formcli run {log}` writes its log"
        raise fail(f"{exc}{hint}") from None
    if summary["problems"] and not summary["steps"]:
        raise fail(f"{log}: no step could be read; " + "; ".join(summary["problems"]))
    for text in summary["problems"]:
        warn(f"{log}: {text}")
    if as_json:
        import json

        typer.echo(json.dumps(summary, indent=2, allow_nan=False, default=_json_default))
    else:
        _print_summary(summary, log)


def schema() -> None:
    """Print the JSON Schema of scenario files (for editors and validators)."""
    # the file made from the models (a test keeps it so): no pydantic, no models to build
    from formcli.scenario.schema_file import shipped

    typer.echo(shipped(), nl=False)


@app.command("check-solver", hidden=True)
def check_solver(name: str) -> None:
    """Fail with exit 2 when NAME is not a usable solver (used by scripts)."""
    from formcli.solvers import SolverUnavailable, UnknownSolver, get_solver

    try:
        get_solver(name)
    except (UnknownSolver, SolverUnavailable) as exc:
        raise fail(exc) from None


def _json_default(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON serialisable: {value!r}")


def _fmt_range(pair: list) -> str:
    from formcli.terminal.tables import fixed  # (rich.console: only when a table prints)

    if pair[0] is None:
        return "-"
    return f"[{fixed(pair[0], 4)}, {fixed(pair[1], 4)}]"


def _end_time(summary: dict) -> float:
    """Time of the last step a summary covers (s)."""
    if not summary["steps"] or summary["dt"] is None:  # dt None: the log's is not a number
        return 0.0
    return (summary["steps"] - 1) * summary["dt"]


def _print_summary(summary: dict, path: Path, message: bool = True) -> None:
    from formcli.safety import verdict_lines
    from formcli.terminal.console import console
    from formcli.terminal.tables import Column, Group, print_fitted

    robots = summary["robots"]

    def ranges(key: str, header: str) -> Column:
        return Column(header, [_fmt_range(r[key]) for r in robots.values()])

    def final(key: str, fmt: str, header: str) -> Column:
        cells = [("-" if r[key] is None else format(r[key], fmt)) for r in robots.values()]
        return Column(header, cells, "right")

    roles = [
        r["role"] if r["leader"] is None else f"follows {r['leader']}" for r in robots.values()
    ]
    groups = [
        Group([Column("role", roles)]),
        Group([ranges("tau_r", "tau_r (N·m)"), ranges("tau_l", "tau_l (N·m)")], "wheel torques"),
        Group([ranges("speed", "speed (m/s)"), ranges("omega", "omega (rad/s)")], "speeds"),
        Group(
            [
                final("final_distance_error_m", "+.2e", "dist. err (m)"),
                final("final_angle_error_deg", "+.2e", "angle err (deg)"),
            ],
            "final formation errors",
        ),
    ]
    # names, messages and paths from the log are shown escaped (printable): a log is input
    title = (
        f"{printable(summary['scenario'])} / {printable(summary['solver'])}: "
        f"{counted(summary['steps'], 'step')}"
    )
    print_fitted(console, title, Column("robot", [printable(r) for r in robots]), groups)
    stats = summary["solver_stats"]
    t, it = stats["solve_time_ms"], stats["iterations"]
    if t["median"] is not None:
        # three solve times differ (docs/PERFORMANCE.md, "Three solve times"): say which
        shared = summary["solver"] == "sdn" and len(robots) > 1
        how = " (a step's QPs in one SDN call, its time shared)" if shared else ""
        console.print(
            f"solver: solve time per QP in the loop{how}: median {t['median']:.3f} ms, "
            f"p99 {t['p99']:.3f} ms, "
            f"max {t['max']:.3f} ms; iterations median {it['median']:g}, max {it['max']:g}; "
            f"not converged: {stats['not_converged']}",
            highlight=False,
        )
    if stats.get("policy_uses"):
        uses = ", ".join(
            f"{printable(name)} x{count}" for name, count in stats["policy_uses"].items()
        )
        console.print(f"failure policy used: {uses}", highlight=False)
    for line in verdict_lines(summary.get("formation"), summary.get("safety"), _end_time(summary)):
        console.print(printable(line), highlight=False)  # the consoles read no markup
    status = summary["status"]
    if status == "unfinished":
        status = (
            f"unfinished (the run was killed or is still running); showing the "
            f"{counted(summary['steps'], 'step')} it holds"
        )
    elif summary.get("message") and message:
        status += f" ({printable(summary['message'])})"
    console.print(f"status: {status}; log: {printable(path)}", highlight=False)


# Every command registers here, one line each (``app.command("name")(function)``), in the
# order `formcli --help` lists them: the order of use.
app.command("validate")(validate)
app.command("run")(run)
app.command("inspect")(inspect)
app.command("plot")(plot_command.plot_command)
app.command("layout")(layout_command.layout_command)
app.command("compare")(compare_command.compare_command)
app.command("sweep")(sweep_command)
app.command("solvers")(solvers_command.solvers_command)
app.command("schema")(schema)


def _reflow(doc: str | None) -> str | None:
    """A docstring as help text: paragraphs kept, their line breaks joined (typer's rich
    help prints a docstring's line breaks as they are)."""
    if not doc:
        return doc
    paragraphs = inspect_module.cleandoc(doc).split("\n\n")
    return "\n\n".join(" ".join(line.strip() for line in p.splitlines()) for p in paragraphs)


for _info in app.registered_commands:
    _info.cls = _Command  # (no command sets its own)
    if _info.help is None and _info.callback is not None:
        _info.help = _reflow(_info.callback.__doc__)


def main() -> None:
    """``python -m formcli.cli.main``: the command line, leaving with its exit code after a
    signal (``signals.run_app``)."""
    from formcli.terminal.console import run_guarded
    from formcli.terminal.signals import run_app

    run_guarded(lambda: run_app(app))


if __name__ == "__main__":
    main()
