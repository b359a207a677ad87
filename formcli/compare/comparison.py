"""``formcli compare``: the SDN against reference QP solvers on a scenario's own QPs.

Two views.

**Same QPs.** The closed loop is driven by the reference solver (``--reference``, default
``osqp``). At every step, for every robot, each listed solver solves the identical QP (the
``on_qp`` hook of ``ClosedLoop``, before the reference's answer is applied). Each solver has
one instance per robot, warm-started from its own previous result exactly as the loop
warm-starts its solver (``x = 0``, the shifted plan, and the previous ``z``). Accuracy against
the reference's answer ``x_ref`` on the same QP: ``max_input_diff`` is the largest
``||x - x_ref||_inf`` (N·m, the torque increments), ``max_objective_gap`` the largest
``|f(x) - f(x_ref)|``; the residuals are qpbenchmark's (``formcli.solvers.problem``): primal (bound
violation, row units), dual (``||W x + c - E' z||_inf``) and the duality gap, all computed here
the same way for every solver from the ``x`` and ``z`` it returned. The reference's own
answers are judged by the same residuals on every QP, and the QPs on which it answered less
accurately than a solver are counted (:mod:`formcli.compare.reference`, JSON
``reference_accuracy``, a line under the table): those solvers' differences from ``x_ref``
are then partly the reference's error.

**Closed loop.** The whole scenario is run again with each solver driving
(``ClosedLoop(scenario, solver=NAME)``): final formation errors per follower, torque ranges,
and ``max_position_deviation_m``, the largest distance between a robot's position and its
position in the reference solver's run at the same step.

Timing is the same for every solver: ``Solver.solve``'s ``perf_counter`` around the backend
call (``formcli.solvers.base.Solver`` documents what is inside), in this process, interleaved per QP
with the solver order rotated at every QP, garbage collection paused during the solves
(collected between QPs, outside the timers). Warm-up: each solver instance first solves its
robot's first QP once; that solve is not counted (it pays one-off costs such as CVXPY's
canonicalisation or OSQP's set-up) and is reported as ``warmup_time_ms``. The SDN's kernel is
compiled (or loaded from numba's cache) when the solver is made, never inside a timer, and
reported as ``compile_time_s``.

The command line (flags, checks, output) is :mod:`formcli.cli.compare`, which imports this
module when the command runs.
"""

from __future__ import annotations

import contextlib
import gc
import inspect
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from formcli import errors
from formcli.compare.reference import ReferenceTally, Residuals, reference_note, residuals
from formcli.errors import counted
from formcli.log.epoch import run_epoch_ns
from formcli.records import Obstacle, RunSummary, StepRecord
from formcli.safety import SafetyTracker, bodies
from formcli.solvers import QP, Result, Solver, get_solver
from formcli.terminal.console import console, printable
from formcli.terminal.tables import Column, Group, fixed, print_fitted
from formcli.verdict import VerdictTracker

if TYPE_CHECKING:  # the loop, the log and the scenario are imported when a comparison runs
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import Scenario

# A run stopped by the loop (a failed QP under ``on_failure: abort``, a non-finite value).
ABORTED: tuple[type[BaseException], ...] = tuple(
    e for e in (getattr(errors, "RunAborted", None),) if e is not None
)


@dataclass
class SolverTally:
    """What one solver did on the same QPs as the reference (every robot pooled)."""

    name: str
    times: list[float] = field(default_factory=list)  # s, per counted QP
    iterations: list[int] = field(default_factory=list)
    iterations_reported: bool = True
    not_converged: int = 0
    max_input_diff: float = 0.0
    max_primal_residual: float = 0.0
    max_dual_residual: float = 0.0
    max_duality_gap: float = 0.0
    max_objective_gap: float = 0.0
    warmup_times: list[float] = field(default_factory=list)  # s, one per robot
    compile_time: float | None = None  # s

    def add(self, qp: QP, result: Result, reference: Result) -> Residuals:
        """Count one QP's ``result`` against the reference solver's answer; returns the
        residuals of ``result`` (``compare_reference.residuals``)."""
        self.times.append(result.solve_time)
        self.iterations.append(int(result.iterations))
        if not result.info.get("iterations_reported", True):
            self.iterations_reported = False
        self.not_converged += not result.converged
        found = residuals(qp, result)
        primal, dual, gap = found.values
        if not found.finite:
            self.max_input_diff = self.max_primal_residual = math.inf
            self.max_dual_residual = self.max_duality_gap = self.max_objective_gap = math.inf
            return found
        x = np.asarray(result.x, dtype=float)
        self.max_input_diff = max(self.max_input_diff, _inf(x - reference.x))
        self.max_primal_residual = max(self.max_primal_residual, primal)
        self.max_dual_residual = max(self.max_dual_residual, dual)
        self.max_duality_gap = max(self.max_duality_gap, gap)
        gap = abs(qp.objective(x) - qp.objective(reference.x))
        self.max_objective_gap = max(self.max_objective_gap, gap)
        return found

    def summary(self) -> dict[str, Any]:
        """The JSON block of this solver's same-QP statistics."""
        ms = np.asarray(self.times) * 1e3
        its = np.asarray(self.iterations)
        stats = ms.size > 0
        reported = self.iterations_reported and stats
        return {
            "solve_time_ms": {
                "median": float(np.median(ms)) if stats else None,
                "p99": float(np.percentile(ms, 99)) if stats else None,
                "max": float(ms.max()) if stats else None,
            },
            "iterations": {
                "median": float(np.median(its)) if reported else None,
                "max": int(its.max()) if reported else None,
            },
            "iterations_reported": self.iterations_reported,
            "qps": int(ms.size),
            "not_converged": int(self.not_converged),
            "max_input_diff": self.max_input_diff,
            "max_primal_residual": self.max_primal_residual,
            "max_dual_residual": self.max_dual_residual,
            "max_duality_gap": self.max_duality_gap,
            "max_objective_gap": self.max_objective_gap,
            "warmup_time_ms": 1e3 * max(self.warmup_times) if self.warmup_times else None,
            "compile_time_s": self.compile_time,
        }


class SameQPs:
    """The ``on_qp`` hook that solves every QP of the reference's loop with each solver.

    Parameters
    ----------
    solvers : dict
        Solver name -> backend options.
    reference : ReferenceTally, optional
        Where the reference's own answers are judged (default: one named "reference").
    """

    def __init__(self, solvers: dict[str, dict], reference: ReferenceTally | None = None) -> None:
        self.options = solvers
        self.names = list(solvers)
        self.tallies = {name: SolverTally(name) for name in self.names}
        self.reference = ReferenceTally("reference") if reference is None else reference
        self._instances: dict[tuple[str, str], Solver] = {}
        self._last: dict[tuple[str, str], Result] = {}
        self._count = 0

    def instance(self, name: str, robot: str) -> Solver:
        """The solver ``name`` of ``robot`` (made on first use)."""
        key = (name, robot)
        if key not in self._instances:
            solver = get_solver(name, **self.options[name])
            self._instances[key] = solver
        return self._instances[key]

    def __call__(self, robot: str, step: int, qp: QP, reference: Result) -> None:
        shift = self._count % len(self.names)
        self._count += 1
        judged = self.reference.add(qp, reference)
        for name in self.names[shift:] + self.names[:shift]:
            key = (name, robot)
            solver = self.instance(name, robot)
            if key not in self._last:  # warm-up, not counted
                self.tallies[name].warmup_times.append(_solve(solver, qp, None).solve_time)
                compile_time = getattr(solver, "compile_time", None)  # known after a solve
                if compile_time is not None:
                    self.tallies[name].compile_time = float(compile_time)
            result = _solve(solver, qp, _warm(solver, qp, self._last.get(key)))
            self._last[key] = result
            self.reference.judge(name, judged, self.tallies[name].add(qp, result, reference))
        gc.collect(0)


#: Applied torques this far beyond ``mpc.torque_limits`` (N·m) are not an excess: converged
#: solvers meet a bound to their own tolerance (1e-9 class) and may sit that far outside it.
TORQUE_LIMIT_SLACK_NM = 1e-6


@dataclass
class Trajectory:
    """One closed-loop run: positions per robot and step, torques, final errors."""

    solver: str
    positions: dict[str, list[np.ndarray]] = field(default_factory=dict)  # m, (2,) per step
    torques: dict[str, list[np.ndarray]] = field(default_factory=dict)  # N·m, (2,) per step
    final_distance_error: dict[str, float] = field(default_factory=dict)  # m, followers
    final_angle_error: dict[str, float] = field(default_factory=dict)  # deg, followers
    not_converged: int = 0
    log: str | None = None
    status: str = "completed"  # or "aborted"
    message: str = ""
    tau_min: np.ndarray = field(default_factory=lambda: np.full(2, -np.inf))  # N·m
    tau_max: np.ndarray = field(default_factory=lambda: np.full(2, np.inf))  # N·m
    max_limit_excess: float = 0.0  # N·m, largest torque beyond the limits (and the slack)
    verdict: VerdictTracker | None = None  # the formation verdict, as `run` judges it
    safety: SafetyTracker | None = None  # the safety verdict, as `run` judges it

    @classmethod
    def of(cls, solver: str, scenario: Scenario) -> Trajectory:
        """An empty trajectory of ``solver``'s run, with the scenario's torque limits and
        formation tolerance."""
        lo, hi = scenario.mpc.torque_limits.arrays(2, "torque_limits")
        formation = scenario.formation
        verdict = VerdictTracker(
            [f.name for f in formation.followers], formation.tolerance.to_tolerance()
        )
        safety = SafetyTracker(
            bodies(scenario), [Obstacle.from_json(o.model_dump()) for o in scenario.obstacles]
        )
        return cls(solver, tau_min=lo, tau_max=hi, verdict=verdict, safety=safety)

    def add(self, record: StepRecord) -> None:
        """Record one step."""
        if self.verdict is not None:
            self.verdict.add_step(record)
        if self.safety is not None:
            states = {robot.name: robot.state for robot in record.robots}
            self.safety.add_step(record.time, np.array([states[n] for n in self.safety.names]))
        for robot in record.robots:
            self.positions.setdefault(robot.name, []).append(robot.state[:2].copy())
            self.torques.setdefault(robot.name, []).append(robot.torque.copy())
            with np.errstate(invalid="ignore"):
                excess = np.maximum(robot.torque - self.tau_max, self.tau_min - robot.torque)
            worst = float(np.max(excess, initial=0.0))
            if worst <= TORQUE_LIMIT_SLACK_NM:
                worst = 0.0
            if not worst <= self.max_limit_excess:  # NaN torques count as unbounded
                self.max_limit_excess = worst if worst == worst else math.inf
            if not math.isnan(robot.desired_distance):
                self.final_distance_error[robot.name] = float(robot.distance_error)
                self.final_angle_error[robot.name] = float(np.rad2deg(robot.angle_error))
            self.not_converged += robot.solve.solver_failed

    def deviation(self, reference: Trajectory) -> dict[str, float]:
        """Largest position distance (m) per robot from ``reference`` at the same step."""
        out = {}
        for name, positions in self.positions.items():
            a = np.asarray(positions)
            b = np.asarray(reference.positions[name])
            k = min(len(a), len(b))
            out[name] = float(np.max(np.linalg.norm(a[:k] - b[:k], axis=1), initial=0.0))
        return out

    def summary(self, reference: Trajectory) -> dict[str, Any]:
        """The JSON block ``closed_loop`` of this run."""
        deviation = self.deviation(reference)
        ranges = {}
        for name, torques in self.torques.items():
            t = np.asarray(torques)
            ranges[name] = {
                "tau_r": [float(t[:, 0].min()), float(t[:, 0].max())],
                "tau_l": [float(t[:, 1].min()), float(t[:, 1].max())],
            }
        return {
            "final_distance_error_m": dict(self.final_distance_error),
            "final_angle_error_deg": dict(self.final_angle_error),
            "max_position_deviation_m": max(deviation.values(), default=0.0),
            "position_deviation_m": deviation,
            "torque_range_nm": ranges,
            "not_converged": int(self.not_converged),
            "max_torque_limit_excess_nm": self.max_limit_excess,
            "steps": len(next(iter(self.positions.values()), [])),
            "status": self.status,
            "message": self.message,
            "log": self.log,
            "formation": None
            if self.verdict is None
            else self.verdict.verdict(status=self.status).to_json(),
            "safety": None if self.safety is None else self.safety.verdict().to_json(),
        }


def solver_options(scenario: Scenario, name: str) -> dict:
    """The options ``name`` runs with: the scenario's when it is the scenario's solver."""
    return dict(scenario.solver.options) if name == scenario.solver.name else {}


def same_qps(
    scenario: Scenario,
    names: list[str],
    reference: str,
    steps: int,
    advance: Callable[[], None] = lambda: None,
) -> tuple[dict[str, SolverTally], Trajectory, ReferenceTally]:
    """Run view 1: the reference drives, every listed solver solves the same QPs.

    Returns
    -------
    tallies : dict
        Solver name -> its ``SolverTally``.
    trajectory : Trajectory
        The reference's closed loop (the trajectory of view 2's deviations).
    judged : ReferenceTally
        The reference's own answers, judged by the same residuals as the solvers'.
    """
    judged = ReferenceTally(reference)
    hook = SameQPs({name: solver_options(scenario, name) for name in names}, judged)
    loop = make_loop(scenario, reference, on_qp=hook)
    judged.options = _options_of(loop)
    trajectory = Trajectory.of(reference, scenario)
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    try:
        for record in loop.run(steps):
            trajectory.add(record)
            advance()
    finally:
        if enabled:
            gc.enable()
    return hook.tallies, trajectory, judged


def _options_of(loop: ClosedLoop) -> dict[str, Any]:
    """The options the loop's solver runs with, its defaults merged in (``settings`` of a
    reference backend, with its ``audit_tol``; else the options it was made with)."""
    agents = getattr(loop, "agents", [])
    if not agents:
        return {}
    solver = agents[0].solver
    settings = getattr(solver, "settings", None)
    options = dict(getattr(solver, "options", {}) or {})
    if isinstance(settings, dict):
        return {**options, **settings}
    return options


def closed_loop(
    scenario: Scenario,
    name: str,
    steps: int,
    log: tuple[Path, str, Path] | None = None,
    advance: Callable[[], None] = lambda: None,
) -> Trajectory:
    """Run view 2 for one solver; with ``log = (path, scenario_text, scenario_path)``, log it.

    A run the loop stops (``RunAborted``: a non-finite answer) ends there, with
    ``Trajectory.status`` "aborted" and the loop's message; its log is closed as aborted.
    """
    from formcli.log.run_info import run_info
    from formcli.log.writer import RunLogWriter, signals_held

    loop = make_loop(scenario, name)
    trajectory = Trajectory.of(name, scenario)
    with contextlib.ExitStack() as stack:  # the log is finalised even on Ctrl-C
        writer = None
        if log is not None:
            path, text, scenario_path = log
            info = run_info(scenario, text, scenario_path, loop, steps)
            epoch = run_epoch_ns()
            # a log being created is a log being written: compare's stop waits for the
            # writer to be on the stack (that finalises it), never leaves its partial file
            with signals_held():
                writer = stack.enter_context(RunLogWriter(path, info, force=True, epoch_ns=epoch))
            trajectory.log = str(path)
        try:
            for record in loop.run(steps):
                if writer is not None:
                    writer.write_step(record)
                trajectory.add(record)
                advance()
        except ABORTED as exc:
            trajectory.status, trajectory.message = "aborted", str(exc)
        if writer is not None:
            done = len(next(iter(trajectory.positions.values()), []))
            writer.close(RunSummary(trajectory.status, done, trajectory.message))
    return trajectory


def make_loop(
    scenario: Scenario, name: str, on_qp: Callable[[str, int, QP, Result], None] | None = None
) -> ClosedLoop:
    """The closed loop driven by ``name``, applying a finite answer that did not converge.

    A comparison runs to the end whatever the scenario's ``solver.on_failure`` says: such an
    answer is applied and counted in ``not_converged`` (``on_failure="apply"``, where the
    loop has failure policies). It is marked, not clamped: ``Trajectory`` records how far the
    applied torques went beyond ``mpc.torque_limits`` (``max_torque_limit_excess_nm``) and
    the table calls such a run not valid. Clamping would make a third controller, neither the
    solver's answer nor the MPC's, and hide the failure the comparison exists to show.
    """
    from formcli.loop.closed_loop import ClosedLoop

    if "on_failure" in inspect.signature(ClosedLoop).parameters:
        return ClosedLoop(scenario, solver=name, on_qp=on_qp, on_failure="apply")
    return ClosedLoop(scenario, solver=name, on_qp=on_qp)


def compare(
    scenario: Scenario,
    names: list[str],
    reference: str,
    steps: int,
    logs: dict[str, Path] | None = None,
    scenario_text: str = "",
    scenario_path: Path = Path("scenario.yaml"),
    advance: Callable[[], None] = lambda: None,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Both views: the dictionary ``--json`` prints, and each solver's solve times.

    Parameters
    ----------
    scenario : Scenario
    names : list of str
        Solvers to compare (each under its registry name).
    reference : str
        Solver that drives view 1 and whose run is view 2's reference trajectory.
    steps : int
        Control steps of every run.
    logs : dict, optional
        Solver name -> MCAP path for its closed-loop run.
    advance : callable
        Called once per step of every run (progress display).

    Returns
    -------
    results : dict
        As printed by ``--json`` (see the README).
    times_ms : dict
        Solver name -> solve time of each counted QP of view 1 (ms), shape (steps * robots,).
    """
    tallies, reference_run, judged = same_qps(scenario, names, reference, steps, advance)
    out: dict[str, Any] = {
        "reference": reference,
        "scenario": scenario.name,
        "steps": steps,
        "robots": len(scenario.robots),
        "solvers": {},
        "reference_accuracy": judged.summary(),
    }
    for name in names:
        log = None if logs is None else (logs[name], scenario_text, scenario_path)
        run = closed_loop(scenario, name, steps, log, advance)
        entry = tallies[name].summary()
        entry["closed_loop"] = run.summary(reference_run)
        out["solvers"][name] = entry
    return out, {name: 1e3 * np.asarray(tallies[name].times) for name in names}


def _solve(solver: Solver, qp: QP, warm_start: _WarmStart | None) -> Result:
    """``solver.solve``; an exception (a third-party backend's) becomes a failed result."""
    try:
        return solver.solve(qp, warm_start=warm_start)
    except Exception as exc:  # a broken plugin must not end the comparison
        info = {"error": str(exc)}
        return Result(
            np.full(qp.n, np.nan), np.full(qp.p, np.nan), False, "error", 0, math.inf, 0.0, info
        )


def _warm(solver: Solver, qp: QP, last: Result | None) -> _WarmStart | None:
    # the loop's warm start (closed_loop._warm): zero change of the shifted plan, last z
    if last is None or not solver.supports_warm_start or np.shape(last.z) != (qp.p,):
        return None
    return _WarmStart(np.zeros(qp.n), last.z)


@dataclass(frozen=True)
class _WarmStart:
    x: np.ndarray
    z: np.ndarray


def _inf(a: np.ndarray) -> float:
    return float(np.max(np.abs(a), initial=0.0))


def _g(value: float | None, fmt: str = ".2e") -> str:
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf"
    return format(value, fmt)


def print_tables(results: dict[str, Any]) -> None:
    """The two views as tables on standard output, split to fit the terminal's width."""
    ref = results["reference"]
    solvers = results["solvers"]
    names = list(solvers)

    def column(header: str, cells: Iterable[str], justify: str = "right") -> Column:
        return Column(header, list(cells), justify)

    same = solvers.values()
    its = [s["iterations"] for s in same]
    print_fitted(
        console,
        f"{results['scenario']}: same QPs as {ref} ({counted(results['steps'], 'step')}, "
        f"{counted(results['robots'], 'robot')})",
        Column("solver", names),
        [
            Group(
                [
                    column(f"{q} (ms)", (_g(s["solve_time_ms"][q], ".3f") for s in same))
                    for q in ("median", "p99", "max")
                ],
                "solve time",
            ),
            Group(
                [
                    column(
                        "iters med/max",
                        [
                            "n/a" if i["median"] is None else f"{i['median']:g}/{i['max']}"
                            for i in its
                        ],
                    ),
                    column("not conv.", (str(s["not_converged"]) for s in same)),
                ],
                "iterations",
            ),
            Group(
                [
                    column(header, (_g(s[key]) for s in same))
                    for key, header in (
                        ("max_input_diff", "max |x-x_ref|"),
                        ("max_primal_residual", "primal res."),
                        ("max_dual_residual", "dual res."),
                        ("max_duality_gap", "duality gap"),
                        ("max_objective_gap", "obj. gap"),
                    )
                ],
                "accuracy against the reference",
            ),
        ],
    )
    console.print(reference_note(results["reference_accuracy"], _g), highlight=False)
    loops = [s["closed_loop"] for s in same]
    rows = [_closed_loop_label(name, c) for name, c in zip(names, loops, strict=True)]
    followers = _followers(solvers)
    print_fitted(
        console,
        f"closed loop with each solver; deviation from {ref}'s run",
        Column("solver", rows),
        [
            Group(
                [
                    column(
                        f"{f} dist. err (m)",
                        (_g(c["final_distance_error_m"].get(f), "+.2e") for c in loops),
                    )
                    for f in followers
                ],
                "final distance errors",
            ),
            Group(
                [
                    column("max pos. dev. (m)", (_g(c["max_position_deviation_m"]) for c in loops)),
                    column("not conv.", (str(c["not_converged"]) for c in loops)),
                    column("formed", (_formed(c.get("formation")) for c in loops)),
                    column("safe", (_safe(c.get("safety")) for c in loops)),
                    column("closest pair (m)", (_closest(c.get("safety")) for c in loops)),
                ],
                "deviation",
            ),
            Group(
                [
                    column(
                        f"{wheel} (N·m)",
                        (_span(r[wheel] for r in c["torque_range_nm"].values()) for c in loops),
                        "left",
                    )
                    for wheel in ("tau_r", "tau_l")
                ],
                "torque ranges, every robot",
            ),
        ],
    )
    for name, c in zip(names, loops, strict=True):
        excess = c.get("max_torque_limit_excess_nm") or 0.0
        if c["not_converged"] or excess > 0:
            console.print(_unconverged_note(name, c["not_converged"], excess), highlight=False)
    notes = []
    for name, s in solvers.items():
        if s["compile_time_s"]:
            notes.append(f"{name} kernel compiled or loaded once in {s['compile_time_s']:.2f} s")
        if not s["iterations_reported"]:
            notes.append(f"{name} does not report iterations")
    warm = ", ".join(f"{n} {_g(s['warmup_time_ms'], '.1f')}" for n, s in solvers.items())
    notes.append(f"warm-up solve (not counted), ms: {warm}")
    console.print("; ".join(notes) + ".", highlight=False)
    if "plot" in results:
        console.print(f"plot: {printable(results['plot'])}", highlight=False)


_ACCURACY = (
    ("max_input_diff", "max |x - x_ref|", "N·m, torque increments"),
    ("max_primal_residual", "largest primal residual", "row units: N·m"),
    ("max_dual_residual", "largest dual residual", "cost units per N·m"),
    ("max_duality_gap", "largest duality gap", "cost units"),
)


def plot(
    results: dict[str, Any], times_ms: dict[str, np.ndarray], path: Path, force: bool = False
) -> Path:
    """Write the PNG: solve-time distributions (left) and accuracy per solver (right, one
    panel per quantity, each with its unit; a value of exactly 0 is written as "0").

    Parameters
    ----------
    results : dict
        What ``compare`` returns first.
    times_ms : dict
        Solver name -> solve times (ms), shape (qps,).
    path : Path
        PNG to write (its directory must exist), under the rules of every output
        (:class:`formcli.log_files.OutputFile`: never through a link, partial file, lock).
    force : bool
        Replace an existing file at ``path``.
    """
    from matplotlib.figure import Figure  # Agg canvas, no pyplot state; imported when asked
    from matplotlib.ticker import FuncFormatter

    from formcli.log.files import OutputFile

    names = list(results["solvers"])
    fig = Figure(figsize=(11, 5.6), layout="constrained")
    grid = fig.add_gridspec(2, 3, width_ratios=(1.25, 1, 1))
    left = fig.add_subplot(grid[:, 0])
    data = [np.maximum(times_ms[name], 1e-6) for name in names]
    left.boxplot(data, whis=(1, 99), showfliers=True, flierprops={"markersize": 2})
    left.set_xticks(range(1, len(names) + 1), names)
    left.set_yscale("log")
    left.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    left.yaxis.set_minor_formatter(FuncFormatter(_two_and_five))
    left.tick_params(axis="y", which="minor", labelsize="x-small")
    left.set_ylabel("solve time per QP (ms)")
    left.set_title(
        f"solve times, {counted(results['steps'], 'step')} x "
        f"{counted(results['robots'], 'robot')}\n"
        "box: 25-75 %, line: median, whiskers: 1-99 %, dots: beyond",
        fontsize="medium",
    )
    for i, values in enumerate(data, start=1):
        median = float(np.median(values)) if values.size else math.nan
        if math.isfinite(median):
            left.annotate(
                f"{median:.3g}",
                (i + 0.3, median),
                fontsize="small",
                va="center",
                ha="left",
            )
    left.grid(True, which="both", axis="y", alpha=0.3)
    for i, (key, title, unit) in enumerate(_ACCURACY):
        ax = fig.add_subplot(grid[i // 2, 1 + i % 2])
        values = [results["solvers"][name][key] for name in names]
        _accuracy_bars(ax, names, values)
        ax.set_title(f"{title}\n({unit})", fontsize="medium")
    fig.suptitle(
        f"{results['scenario']}: the same QPs solved by each solver; accuracy against "
        f"{results['reference']}",
    )
    with OutputFile(path, force, "--out-dir", "figure") as file:
        fig.savefig(file.file, format="png", dpi=110)
    return path


def _formed(formation: dict[str, Any] | None) -> str:
    """``yes`` / ``no``: the run's formation verdict (``-`` without followers)."""
    if not formation or not formation["robots"]:
        return "-"
    return "yes" if formation["reached"] else "no"


def _safe(safety: dict[str, Any] | None) -> str:
    """``yes`` / ``NO`` (a collision or a limit exceeded): the run's safety verdict."""
    if safety is None:
        return "-"
    return "yes" if safety["safe"] else "NO"


def _closest(safety: dict[str, Any] | None) -> str:
    """The closest pair's centre distance (m), ``-`` with one robot."""
    distance = None if safety is None else safety.get("min_pair_distance_m")
    return "-" if distance is None else f"{distance:.3f}"


def _closed_loop_label(name: str, run: dict[str, Any]) -> str:
    """The solver's name in the closed-loop table, with what went wrong in its run."""
    if run["status"] != "completed":
        return f"{name} ({run['status']} after {counted(run['steps'], 'step')})"
    if (run.get("max_torque_limit_excess_nm") or 0.0) > 0:
        return f"{name} (NOT VALID)"
    if run["not_converged"]:
        return f"{name} (unconverged applied)"
    return name


def _unconverged_note(name: str, not_converged: int, excess: float) -> str:
    """The plain line under the closed-loop table of a run that applied unsolved answers."""
    were, they = ("was", "it") if not_converged == 1 else ("were", "they")
    text = (
        f"{name}: {counted(not_converged, 'answer')} that did not converge {were} applied "
        f"as {they} came "
        "(compare runs every solver to the end, whatever solver.on_failure says)"
    )
    if excess > 0:
        text += (
            f"; the applied torques exceed mpc.torque_limits by up to {_g(excess, '.3g')} N·m: "
            "this closed loop is not a valid controller's and its figures compare nothing"
        )
    return text + "."


def _two_and_five(value: float, _: object) -> str:
    """Minor tick label of a log axis: only at 2 and 5 times a power of ten."""
    if value <= 0:
        return ""
    mantissa = round(value / 10 ** math.floor(math.log10(value)), 6)
    return f"{value:g}" if mantissa in (2.0, 5.0) else ""


def _accuracy_bars(ax: Any, names: list[str], values: list[float | None]) -> None:
    """Bars on a log axis with their values written on them; 0, missing and infinite values
    have no bar and are written at the bottom ("0", "n/a", "inf")."""
    finite = [v for v in values if v is not None and math.isfinite(v) and v > 0]
    if finite:
        low, high = min(finite) / 30, max(finite) * 30
    else:
        low, high = 1e-16, 1e-8
    ax.set_yscale("log")
    ax.set_ylim(low, high)
    positions = np.arange(len(names))
    heights = [v if v is not None and math.isfinite(v) and v > 0 else np.nan for v in values]
    ax.bar(positions, np.nan_to_num(heights, nan=low) - low, 0.6, bottom=low, color="C0")
    for x, v in zip(positions, values, strict=True):
        if v is None:
            text, y = "n/a", low
        elif not math.isfinite(v):
            text, y = "inf", low
        elif v <= 0:
            text, y = "0", low
        else:
            text, y = f"{v:.1e}", v
        ax.annotate(
            text,
            (x, y),
            xytext=(0, 2),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize="small",
            fontweight="bold" if text == "0" else "normal",
        )
    ax.set_xticks(positions, names, fontsize="small")
    ax.grid(True, which="major", axis="y", alpha=0.3)


def _followers(solvers: dict[str, Any]) -> list[str]:
    names: list[str] = []
    for s in solvers.values():
        for name in s["closed_loop"]["final_distance_error_m"]:
            if name not in names:
                names.append(name)
    return names


def _span(pairs: Iterable[list[float]]) -> str:
    pairs = list(pairs)
    if not pairs:
        return "-"
    low, high = min(p[0] for p in pairs), max(p[1] for p in pairs)
    return f"[{fixed(low, 4, sign=True)}, {fixed(high, 4, sign=True)}]"
