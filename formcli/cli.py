"""The ``formcli`` command line: run scenarios, inspect logs, print the scenario schema.

Every error a user can fix (missing file, bad YAML, failed validation, unknown solver, an
output file that exists) is printed as one paragraph on stderr with exit code 2, no traceback.
"""

from __future__ import annotations

import json
import math
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from solvers import SolverUnavailable, UnknownSolver, get_solver

from . import __version__
from .closed_loop import ClosedLoop
from .console import console, err_console, fail
from .errors import UserError
from .log_reader import LogError, read_log, summarize
from .log_writer import RunLogWriter
from .records import RobotInfo, RunInfo, RunSummary
from .scenario import Scenario, load_scenario

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Model predictive control of leader-follower robot formations, solved by a "
    "simplified dual neural network.",
)
_VERSIONED_PACKAGES = ("formcli", "numpy", "scipy", "osqp", "qpsolvers", "mcap", "pydantic")


def _versions() -> dict[str, str]:
    found = {"python": sys.version.split()[0]}
    for package in _VERSIONED_PACKAGES:
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = __version__ if package == "formcli" else "not installed"
    return found


def _run_info(scenario: Scenario, text: str, path: Path, loop: ClosedLoop, steps: int) -> RunInfo:
    robots = []
    for robot in scenario.robots:
        follower = scenario.follower(robot.name)
        robots.append(
            RobotInfo(
                name=robot.name,
                role="leader" if follower is None else "follower",
                leader=None if follower is None else follower.leader,
                mass=robot.mass,
                wheel_radius=robot.wheel_radius,
                half_axle=robot.half_axle,
                inertia=robot.inertia,
            )
        )
    return RunInfo(
        scenario_name=scenario.name,
        scenario_text=text,
        scenario_path=str(path),
        solver=loop.solver_name,
        solver_options=dict(loop.solver_options),
        dt=scenario.simulation.dt,
        steps=steps,
        robots=tuple(robots),
        versions=_versions(),
    )


@app.command()
def run(
    scenario_path: Annotated[Path, typer.Argument(metavar="SCENARIO", help="Scenario YAML file.")],
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="MCAP log to write [default: SCENARIO-SOLVER.mcap]."),
    ] = None,
    solver: Annotated[
        str | None, typer.Option("--solver", help="Solver name (overrides the scenario's).")
    ] = None,
    steps: Annotated[
        int | None, typer.Option("--steps", min=1, help="Run only this many control steps.")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing log.")] = False,
) -> None:
    """Close the formation loop over the scenario and log every step to MCAP."""
    try:
        scenario, text = load_scenario(scenario_path)
        loop = ClosedLoop(scenario, solver=solver)
    except UserError as exc:
        raise fail(str(exc)) from None
    except (UnknownSolver, SolverUnavailable) as exc:
        raise fail(f"--solver / solver.name: {exc}") from None
    except (TypeError, ValueError) as exc:  # solver options the backend rejects
        raise fail(f"{scenario_path}: solver.options: {exc}") from None
    total = scenario.simulation.steps if steps is None else steps
    if out is None:
        out = Path(f"{scenario_path.stem}-{loop.solver_name}.mcap")
    if out.exists() and not force:
        raise fail(f"{out} exists; pass --force to overwrite it or choose --out PATH")
    if out.is_dir():
        raise fail(f"--out {out} is a directory; give a file name such as {out}/run.mcap")
    info = _run_info(scenario, text, scenario_path, loop, total)
    try:
        writer = RunLogWriter(out, info, force=force)
    except OSError as exc:
        raise fail(f"--out {out}: cannot write the log ({exc})") from None
    with writer:
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            console=err_console,
            transient=True,
        ) as progress:
            task = progress.add_task(f"{scenario.name} / {loop.solver_name}", total=total)
            for record in loop.run(total):
                writer.write_step(record)
                progress.advance(task)
        writer.close(RunSummary(status="completed", steps=total))
    summary = summarize(read_log(out))
    _print_summary(summary, out)
    compile_time = getattr(loop.agents[0].solver, "compile_time", 0.0)
    if compile_time:
        console.print(
            f"solver kernel compiled or loaded once in {compile_time:.2f} s (not in solve times)",
            highlight=False,
        )
    if summary["solver_stats"]["not_converged"]:
        err_console.print(
            f"[bold yellow]warning:[/] {summary['solver_stats']['not_converged']} QPs did not "
            "converge; their answers were applied (see the solver topics in the log)."
        )


@app.command()
def inspect(
    log: Annotated[Path, typer.Argument(help="MCAP log written by `formcli run`.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Summarise a run log: ranges per robot, formation errors, solver statistics."""
    if not log.exists():
        raise fail(f"{log}: the file does not exist; check the path")
    try:
        summary = summarize(read_log(log))
    except LogError as exc:
        raise fail(f"{log}: {exc}") from None
    if as_json:
        typer.echo(json.dumps(summary, indent=2, allow_nan=False, default=_json_default))
    else:
        _print_summary(summary, log)


@app.command()
def schema() -> None:
    """Print the JSON Schema of scenario files (for editors and validators)."""
    typer.echo(json.dumps(Scenario.model_json_schema(), indent=2))


@app.command("check-solver", hidden=True)
def check_solver(name: str) -> None:
    """Fail with exit 2 when NAME is not a usable solver (used by scripts)."""
    try:
        get_solver(name)
    except (UnknownSolver, SolverUnavailable) as exc:
        raise fail(str(exc)) from None


def _json_default(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    raise TypeError(f"not JSON serialisable: {value!r}")


def _fmt_range(pair: list) -> str:
    if pair[0] is None:
        return "-"
    return f"[{pair[0]:.4f}, {pair[1]:.4f}]"


def _print_summary(summary: dict, path: Path) -> None:
    table = Table(title=f"{summary['scenario']} / {summary['solver']}: {summary['steps']} steps")
    for column in ("robot", "role", "tau_r (N·m)", "tau_l (N·m)", "speed (m/s)", "omega (rad/s)"):
        table.add_column(column, no_wrap=True)
    table.add_column("dist. err (m)", justify="right")
    table.add_column("angle err (deg)", justify="right")
    for name, robot in summary["robots"].items():
        d = robot["final_distance_error_m"]
        a = robot["final_angle_error_deg"]
        table.add_row(
            name,
            robot["role"] if robot["leader"] is None else f"follows {robot['leader']}",
            _fmt_range(robot["tau_r"]),
            _fmt_range(robot["tau_l"]),
            _fmt_range(robot["speed"]),
            _fmt_range(robot["omega"]),
            "-" if d is None else f"{d:+.4f}",
            "-" if a is None else f"{a:+.3f}",
        )
    console.print(table)
    stats = summary["solver_stats"]
    t, it = stats["solve_time_ms"], stats["iterations"]
    if t["median"] is not None:
        console.print(
            f"solver: solve time median {t['median']:.3f} ms, p99 {t['p99']:.3f} ms, "
            f"max {t['max']:.3f} ms; iterations median {it['median']:g}, max {it['max']:g}; "
            f"not converged: {stats['not_converged']}",
            highlight=False,
        )
    console.print(f"status: {summary['status']}; log: {path}", highlight=False)


# Commands that live in modules of their own register here, one line each:
# app.command("name")(module.function)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
