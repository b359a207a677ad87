"""The Python API, for notebooks and scripts: load a scenario, run it, read a run back.

::

    import formcli

    run = formcli.run("scenarios/paper.yaml", steps=100)   # or a dict, or formcli.load(...)
    run.final_errors()                    # {"follower1": (m, deg), ...}
    run.robots["follower1"].state[:, 0]   # x (m), shape (k,)
    df = run.frame()                      # pandas: one row per robot and step
    run.solver_stats.solve_time_ms_median # the numbers of `formcli inspect --json`
    run.verdict.reached                   # the formation verdict (formation.tolerance)
    run.safety.safe                       # the safety verdict (collisions, limits)
    again = formcli.read_run("paper-sdn.mcap")  # the same object, from a log
    for step in formcli.read_steps("paper-sdn.mcap"):  # one step at a time (large fleets)
        step.state[:, 0]                  # every robot's x (m) at step.time, shape (R,)

A run always goes through a log: ``run`` writes the MCAP log that ``formcli run`` writes (to
``log``, or to a temporary file removed afterwards) and reads it back, so a ``Run`` holds the
very numbers ``formcli inspect`` and Foxglove show, whether it comes from ``run`` or from
``read_run``. Scenarios are validated as by the CLI, and bad input raises the CLI's errors:
``ScenarioError`` (a ``UserError``) with every problem of the file or dict.
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from formcli.errors import RunAborted, ScenarioError, SolverSetupError, UserError, counted
from formcli.log.epoch import run_epoch_ns
from formcli.log.files import OutputPathError, check_name, check_output
from formcli.log.reader import LoggedStep, RobotLog, RunLog, iter_steps, read_log, summarize
from formcli.log.recording import RunRecorder
from formcli.log.run_info import run_info
from formcli.log.writer import RunLogWriter
from formcli.loop.closed_loop import ClosedLoop
from formcli.records import RunSummary
from formcli.safety import SafetyVerdict, verdict_lines
from formcli.scenario import Scenario, ScenarioFile, read_scenario, scenario_from_data
from formcli.terminal.signals import interrupted
from formcli.verdict import FormationVerdict

if TYPE_CHECKING:  # pandas is imported when a frame is asked for, not with formcli
    import pandas as pd

ScenarioSource = str | os.PathLike | Mapping[str, Any] | Scenario | ScenarioFile
"""A scenario file's path, the scenario as a dict (the file's YAML as Python data), a
``Scenario`` model, or the result of :func:`load`."""

#: Columns of :meth:`Run.frame` after ``robot``, ``step`` and ``time``: the log's field
#: names (units in ``formcli/log/schema.py`` and docs/API.md) and how to get each from a
#: ``RobotLog``.
_COLUMNS: tuple[tuple[str, Any], ...] = (
    ("x", lambda r: r.state[:, 0]),
    ("y", lambda r: r.state[:, 1]),
    ("psi", lambda r: r.state[:, 2]),
    ("u", lambda r: r.state[:, 3]),
    ("omega", lambda r: r.state[:, 4]),
    ("tau_r", lambda r: r.torque[:, 0]),
    ("tau_l", lambda r: r.torque[:, 1]),
    ("ref_x", lambda r: r.reference[:, 0]),
    ("ref_y", lambda r: r.reference[:, 1]),
    ("ref_psi", lambda r: r.reference[:, 2]),
    ("distance", lambda r: r.distance),
    ("desired_distance", lambda r: r.desired_distance),
    ("distance_error", lambda r: r.distance_error),
    ("angle_deg", lambda r: r.angle_deg),
    ("desired_angle_deg", lambda r: r.desired_angle_deg),
    ("angle_error_deg", lambda r: r.angle_error_deg),
    ("tracking_error", lambda r: r.tracking_error),
    ("converged", lambda r: r.converged),
    ("iterations", lambda r: r.iterations),
    ("residual", lambda r: r.residual),
    ("solve_time_ms", lambda r: r.solve_time_ms),
    ("status", lambda r: np.array(r.status, dtype=object)),
    ("policy", lambda r: np.array(r.policy, dtype=object)),
    ("speed_slack_mps", lambda r: r.slack[:, 0]),
    ("turn_slack_radps", lambda r: r.slack[:, 1]),
    ("robots_slack_m", lambda r: r.slack[:, 2]),
    ("obstacles_slack_m", lambda r: r.slack[:, 3]),
)


def check_argument(name: str, value: Any, accepts: str, *kinds: type) -> None:
    """Refuse an API argument that is not of one of ``kinds`` (a bool is never an int).

    Raises
    ------
    TypeError
        Naming the argument, what it accepts and what it was given: ``steps=2.5: expected
        a whole number of steps (int), found float 2.5``.
    """
    if isinstance(value, bool) and bool not in kinds:
        ok = False
    else:
        ok = isinstance(value, kinds)
    if not ok:
        shown = repr(value)
        if len(shown) > 60:
            shown = shown[:57] + "..."
        raise TypeError(f"{name}={shown}: expected {accepts}, found {type(value).__name__}")


_PATH_KINDS = (str, os.PathLike)


def load(source: ScenarioSource, solver: str | None = None) -> ScenarioFile:
    """Read and validate a scenario, with the checks and errors of ``formcli run``.

    Parameters
    ----------
    source : str, PathLike, mapping, Scenario or ScenarioFile
        A scenario file, or its content as Python data (``{"robots": [...], "mpc": {...}}``;
        tuples and numpy values are taken as lists and numbers). A ``Scenario`` model (for
        example one changed with ``model_copy(update=...)``, which does not validate) is
        validated again as its data (``Scenario.file_data``: a horizon the file left unset
        follows a changed ``simulation.dt``). A ``ScenarioFile`` is returned as it is.
    solver : str, optional
        The solver that will replace the scenario's ``solver.name`` (as ``--solver``): the
        scenario's own name is then not checked.

    Returns
    -------
    ScenarioFile
        ``.scenario`` is the validated model (``.scenario.mpc.horizon``, ...), ``.text`` the
        YAML a log attaches, ``.path`` the file (``<dict>`` for data).

    Raises
    ------
    ScenarioError
        Every problem of the file or data at once, each as ``FILE:LINE:COLUMN: field.path:
        what is wrong (found ...)`` (``<dict>: field.path: ...`` for data; data that holds
        itself is refused at the field where the cycle closes).
    TypeError
        ``source`` or ``solver`` of another type (``load(None)``, ``load(3)``), naming the
        argument and what it accepts.
    """
    check_argument(
        "source",
        source,
        "a scenario file's path (str or PathLike), its data (a mapping), a Scenario or a "
        "ScenarioFile",
        *_PATH_KINDS,
        Mapping,
        Scenario,
        ScenarioFile,
    )
    if solver is not None:
        check_argument("solver", solver, "a solver's name (str) or None", str)
    if isinstance(source, ScenarioFile):
        return source
    if isinstance(source, Scenario):
        source = source.file_data()
    if isinstance(source, Mapping):
        return scenario_from_data(source, check_solvers=True, solver_override=solver)
    return read_scenario(source, check_solvers=True, solver_override=solver)


@dataclass(frozen=True)
class SolverStats:
    """Solver statistics of a run, pooled over every robot's QP of every step.

    The numbers of ``formcli inspect --json``'s ``solver_stats``; robots a solver did not run
    for (status ``skipped``, after an abort) are left out. None for a run without steps.

    Attributes
    ----------
    solve_time_ms_median, solve_time_ms_p99, solve_time_ms_max : float or None
        Wall-clock solve time per QP (ms); the only numbers of a run that are not
        deterministic.
    iterations_median : float or None
        Solver iterations per QP (-).
    iterations_max : int or None
        Most iterations of one QP (-).
    not_converged : int
        QPs the solver did not solve (-).
    policy_uses : dict[str, int]
        Failure policy (``hold``, ``fallback:NAME``, ``abort``) -> robot-steps it was used at.
    """

    solve_time_ms_median: float | None
    solve_time_ms_p99: float | None
    solve_time_ms_max: float | None
    iterations_median: float | None
    iterations_max: int | None
    not_converged: int
    policy_uses: dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_summary(cls, stats: Mapping[str, Any]) -> SolverStats:
        """From the ``solver_stats`` of :func:`formcli.log.reader.summarize`."""
        times, iterations = stats["solve_time_ms"], stats["iterations"]
        return cls(
            solve_time_ms_median=times["median"],
            solve_time_ms_p99=times["p99"],
            solve_time_ms_max=times["max"],
            iterations_median=iterations["median"],
            iterations_max=iterations["max"],
            not_converged=int(stats["not_converged"]),
            policy_uses=dict(stats.get("policy_uses", {})),
        )


@dataclass(frozen=True)
class Run:
    """One closed-loop run: every robot's time series and the run's statistics.

    Made by :func:`run` or :func:`read_run`, both from the run's log.

    Attributes
    ----------
    scenario : str
        The scenario's ``name``.
    solver : str
        The solver that drove the loop.
    dt : float
        Sample time (s).
    steps : int
        Control steps recorded, ``k`` (every array below has length ``k``).
    status : str
        ``"completed"``, ``"aborted"`` (a QP not solved under ``on_failure: abort``, or a
        non-finite value: ``message`` says which robot and step), ``"interrupted"`` or
        ``"unfinished"`` (a log whose run was killed or is still going).
    message : str
        The run's closing message ("" when it completed).
    robots : dict[str, RobotLog]
        Name -> that robot's numpy arrays, in the scenario's order: ``time`` (k,) s,
        ``state`` (k, 5) x m, y m, psi rad, u m/s, omega rad/s, ``torque`` (k, 2) N·m,
        ``reference`` (k, 3), ``distance_error`` (k,) m and ``angle_error_deg`` (k,) deg
        (NaN for the root leader), the solver's ``converged``, ``iterations``, ``residual``,
        ``solve_time_ms`` (k,), and its ``role`` and ``leader``. See docs/API.md.
    solver_stats : SolverStats
        As ``formcli inspect --json`` reports them.
    verdict : FormationVerdict
        Whether the formation was reached and held (``formation.tolerance``): ``reached``,
        per follower ``settled_at_s`` (s) and the largest errors after it (m, deg), ``line()``
        for a person; judged from the steps recorded, as ``formcli inspect`` does.
    summary : dict
        ``formcli inspect --json``'s whole summary of the log.
    log_path : Path or None
        The log the run was read from; None when :func:`run` wrote it to a temporary file.
    log : RunLog
        Everything read from the log (metadata, versions, the scenario text).
    safety : SafetyVerdict
        Whether the run was safe (docs/SAFETY.md): ``safe``, ``collisions`` (steps with
        bodies overlapping), the closest pair, the smallest obstacle clearance, the limit
        violations and per robot its record; ``line()`` for a person; the ``safety`` of
        ``formcli inspect --json``.
    """

    scenario: str
    solver: str
    dt: float
    steps: int
    status: str
    message: str
    robots: dict[str, RobotLog]
    solver_stats: SolverStats
    verdict: FormationVerdict
    summary: dict
    log_path: Path | None
    log: RunLog
    safety: SafetyVerdict = field(default_factory=SafetyVerdict)

    @classmethod
    def from_log(cls, log: RunLog, log_path: Path | None) -> Run:
        """The ``Run`` of a log read by :func:`formcli.log.reader.read_log`."""
        summary = summarize(log)
        end_s = max((float(r.time[-1]) for r in log.robots.values() if r.time.size), default=0.0)
        return cls(
            scenario=summary["scenario"],
            solver=summary["solver"],
            dt=summary["dt"],
            steps=summary["steps"],
            status=summary["status"],
            message=summary["message"],
            robots=dict(log.robots),
            solver_stats=SolverStats.from_summary(summary["solver_stats"]),
            verdict=FormationVerdict.from_json(summary["formation"], end_s),
            summary=summary,
            log_path=log_path,
            log=log,
            safety=SafetyVerdict.from_json(summary["safety"]),
        )

    def verdict_lines(self) -> list[str]:
        """The formation and the safety line, as ``formcli run`` and ``inspect`` print them
        (``formation reached`` only for a safe run that kept its formation once settled)."""
        end_s = float(self.time[-1]) if self.time.size else 0.0
        return verdict_lines(self.summary["formation"], self.summary["safety"], end_s)

    @property
    def completed(self) -> bool:
        """True when the run went through every step it was asked for."""
        return self.status == "completed"

    @property
    def time(self) -> np.ndarray:
        """Times of the recorded steps, shape (k,), s (the same for every robot)."""
        first = next(iter(self.robots.values()), None)
        return np.zeros(0) if first is None else first.time

    @property
    def followers(self) -> list[str]:
        """Names of the robots that follow a leader, in the scenario's order."""
        return [name for name, r in self.robots.items() if r.leader is not None]

    def final_errors(self) -> dict[str, tuple[float, float]]:
        """Each follower's formation errors at the last step: ``(distance m, angle deg)``.

        The ``final_distance_error_m`` and ``final_angle_error_deg`` of ``formcli inspect
        --json``; NaN where the log has no finite value.
        """
        robots = self.summary["robots"]
        out = {}
        for name in self.followers:
            d, a = robots[name]["final_distance_error_m"], robots[name]["final_angle_error_deg"]
            out[name] = (math.nan if d is None else d, math.nan if a is None else a)
        return out

    def frame(self, robot: str | None = None) -> pd.DataFrame:
        """The time series as a pandas DataFrame.

        Parameters
        ----------
        robot : str, optional
            One robot: a frame indexed by ``time`` (s), one row per step. None: every
            robot, one row per robot and step, with columns ``robot``, ``step`` and ``time``
            first (``frame().groupby("robot")`` splits it again).

        Returns
        -------
        pandas.DataFrame
            Columns named as the log's fields, in its units: ``x``, ``y`` (m), ``psi`` (rad),
            ``u`` (m/s), ``omega`` (rad/s), ``tau_r``, ``tau_l`` (N·m), ``ref_x``, ``ref_y``
            (m), ``ref_psi`` (rad), ``distance``, ``desired_distance``, ``distance_error``
            (m), ``angle_deg``, ``desired_angle_deg``, ``angle_error_deg`` (deg),
            ``tracking_error`` (m), ``converged``, ``iterations``, ``residual``,
            ``solve_time_ms`` (ms), ``status``, ``policy``, the safety slacks
            ``speed_slack_mps``, ``turn_slack_radps``, ``robots_slack_m``,
            ``obstacles_slack_m`` (0 where kept). Formation columns are NaN for the root
            leader.

        Raises
        ------
        KeyError
            ``robot`` is not a robot of the run (the message lists them).
        """
        import pandas as pd

        if robot is not None:
            if robot not in self.robots:
                raise KeyError(f"no robot '{robot}' in this run; robots: {', '.join(self.robots)}")
            log = self.robots[robot]
            data = {"step": log.step, **{name: get(log) for name, get in _COLUMNS}}
            return pd.DataFrame(data, index=pd.Index(log.time, name="time"))
        frames = [self.frame(name).reset_index().assign(robot=name) for name in self.robots]
        whole = pd.concat(frames, ignore_index=True)
        first = ["robot", "step", "time"]
        return whole[first + [c for c in whole.columns if c not in first]]


def run(
    source: ScenarioSource,
    *,
    solver: str | None = None,
    steps: int | None = None,
    log: str | os.PathLike | None = None,
    force: bool = False,
) -> Run:
    """Run a scenario in closed loop, as ``formcli run`` does, and return its time series.

    Parameters
    ----------
    source : str, PathLike, mapping, Scenario or ScenarioFile
        The scenario (see :func:`load`).
    solver : str, optional
        Solver name, replacing the scenario's ``solver.name`` (``--solver``).
    steps : int, optional
        Run only this many control steps (at most the scenario's ``duration / dt``).
    log : str or PathLike, optional
        Keep the MCAP log here (``formcli inspect``, ``plot`` and Foxglove read it). Without
        it the log goes to a temporary file that is removed once read.
    force : bool
        Replace an existing ``log`` (and its ``.NAME.partial``); otherwise that is an error.

    Returns
    -------
    Run
        Read back from the log. A run stopped by an unsolved QP under ``on_failure: abort``
        or by a non-finite value returns with ``status == "aborted"`` and a
        ``RuntimeWarning`` carrying its message, holding every step up to the failed one.

    Raises
    ------
    ScenarioError, UserError
        Bad input, as ``formcli run`` reports it (exit code 2 there): the scenario's
        problems, an unknown solver or options it rejects, ``steps`` beyond the duration,
        a log path that exists (without ``force``) or cannot be written. Nothing has run.
    TypeError
        ``steps`` is not an int (or None; ``True``, ``2.5``, ``"3"`` and NaN are refused), or
        ``force`` not a bool: nothing has run.
    KeyboardInterrupt
        Re-raised after the log, if kept, is finalised with status ``"interrupted"``.
    """
    _check_run_arguments(steps, force)
    if log is not None:
        check_argument("log", log, "a file path (str or PathLike) or None", *_PATH_KINDS)
    file = load(source, solver)
    scenario = file.scenario
    available = scenario.simulation.steps
    total = available if steps is None else int(steps)
    if not 1 <= total <= available:
        sim = scenario.simulation
        raise UserError(
            f"steps={steps}: the scenario has {counted(available, 'step')} (simulation.duration "
            f"{sim.duration:g} s / dt {sim.dt:g} s); use 1 to {available}, or lengthen "
            f"simulation.duration in {file.path}"
        )
    try:
        loop = ClosedLoop(scenario, solver=solver)
    except SolverSetupError as exc:
        if exc.loc is None:
            raise UserError(f"solver={solver!r}: {exc.message}") from None
        raise file.error(exc.loc, exc.message) from None
    with _log_target(log, force, file.path) as target:
        try:
            info = run_info(scenario, file.text, file.path, loop, total)
            writer = RunLogWriter(target, info, force, epoch_ns=run_epoch_ns())
        except OSError as exc:
            raise UserError(f"log={log}: cannot write the log ({exc})") from None
        summary = _drive(loop, writer, total)
        result = Run.from_log(read_log(target), None if log is None else target)
    if summary.status == "aborted":
        warnings.warn(f"the run aborted: {summary.message}", RuntimeWarning, stacklevel=2)
    return result


def _check_run_arguments(steps: object, force: object) -> None:
    """``steps`` an int or None, ``force`` a bool: a value of another type is a mistake
    (``force="no"`` is true, ``steps=2.5`` and ``steps=True`` are not counts), never
    converted."""
    if not isinstance(force, bool):
        raise TypeError(
            f"run(force=...) must be True or False, not {type(force).__name__} {force!r}"
        )
    if steps is not None:
        check_argument("steps", steps, "a whole number of steps (int) or None", int, np.integer)


def read_run(path: str | os.PathLike) -> Run:
    """Read a log written by ``formcli run`` (or :func:`run`) into a :class:`Run`.

    Unfinished logs (``.NAME.partial`` of a killed run) are read as far as they go, with
    ``status == "unfinished"``.

    Raises
    ------
    UserError
        The file does not exist.
    TypeError
        ``path`` is not a str or PathLike (``read_run(None)``).
    LogError
        It is not an MCAP file, or not a formcli run log.
    """
    check_argument("path", path, "a log file's path (str or PathLike)", *_PATH_KINDS)
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: the file does not exist; check the path")
    return Run.from_log(read_log(path), path)


def read_steps(path: str | os.PathLike) -> Iterator[LoggedStep]:
    """The steps of a log one at a time, each with every robot's record, in one pass whose
    memory does not grow with the number of steps (a :class:`Run` holds every step at once:
    a 10,000-robot run of 100 s is 20 million robot-steps).

    Each ``LoggedStep`` has ``step``, ``time`` (s), ``names`` (the robots, in the scenario's
    order) and the arrays of ``Run.robots[NAME]`` robot-first: ``state`` (R, 5), ``torque``
    (R, 2), ``reference`` (R, 3), ``distance_error`` (R,) m, ``angle_error_deg`` (R,),
    ``converged``, ``iterations``, ``residual``, ``solve_time_ms`` (R,), ... (docs/API.md).
    The steps are those :func:`read_run` keeps, with the same numbers.

    Raises
    ------
    UserError
        The file does not exist.
    TypeError
        ``path`` is not a str or PathLike.
    LogError
        It is not an MCAP file, or not a formcli run log (when the iteration reaches it).
    """
    check_argument("path", path, "a log file's path (str or PathLike)", *_PATH_KINDS)
    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: the file does not exist; check the path")
    return iter_steps(path)


def _drive(loop: ClosedLoop, writer: RunLogWriter, total: int) -> RunSummary:
    """Run ``total`` steps into ``writer`` and finalise the log as ``formcli run`` does; the
    summary it closed with."""
    recorder = RunRecorder(loop, writer)
    try:
        for _ in range(total):
            recorder.step()
    except RunAborted as exc:
        recorder.aborted(exc)
        return recorder.close("aborted", str(exc))
    except BaseException as exc:  # a bug: keep what was logged, then let it surface
        if interrupted(exc):  # Ctrl-C (also one that another error wrapped)
            done = recorder.steps_written
            recorder.close("interrupted", f"interrupted after {done} of {counted(total, 'step')}")
            raise
        writer.close(RunSummary("aborted", writer.steps_written, f"{type(exc).__name__}: {exc}"))
        raise
    return recorder.close("completed")


@contextmanager
def _log_target(log: str | os.PathLike | None, force: bool, scenario: Path) -> Iterator[Path]:
    """The path to write the log to: ``log``, checked as ``formcli run`` checks ``--out``
    (never the ``scenario`` file itself), or a file in a temporary directory removed on
    exit."""
    if log is None:
        with tempfile.TemporaryDirectory(prefix="formcli-run-") as folder:
            yield Path(folder) / "run.mcap"
        return
    try:
        check_name(Path(log), "log=")  # first: a name too long makes every other check fail
    except OutputPathError as exc:
        raise UserError(str(exc)) from None
    target = Path(log).expanduser()
    target = target.parent.resolve() / target.name  # a link at the name is refused below
    if target.is_dir():
        example = Path(log) / "run.mcap"
        raise UserError(f"log={log} is a directory; give a file name such as {example}")
    if not target.parent.is_dir():
        raise UserError(f"log={log}: the directory {target.parent} does not exist; create it first")
    if target == scenario.expanduser().resolve():
        raise UserError(f"log={log} is the scenario file itself; choose another log name")
    try:  # the rules of `formcli run --out` (formcli.log.files): links, locks, --force
        check_output(target, force, "log=")
    except OutputPathError as exc:
        raise UserError(str(exc).replace("--force", "force=True")) from None
    yield target


__all__ = [
    "FormationVerdict",
    "Run",
    "ScenarioError",
    "ScenarioSource",
    "SolverStats",
    "UserError",
    "load",
    "read_run",
    "run",
    "read_steps",
]
