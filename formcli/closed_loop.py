"""The closed formation loop: every robot's MPC, solved each step, applied to its plant.

At step k every robot measures its state. In leader-before-follower order each robot builds
its reference over the horizon, solves its QP and fixes its torques; then every plant takes one
forward-Euler step. References:

- the root leader tracks ``leader_reference`` at times (k+1..k+N) dt;
- a follower tracks the desired poses (formation geometry) of its leader's *predicted* poses.
  It uses its leader's measured poses only (positions and heading, no velocities, as in the
  paper): the leader's speed and turn rate are finite differences of its last two poses, held
  constant over the horizon (``formation.predict_leader``). At k = 0, with one measurement
  only, the follower assumes its leader moves at the follower's own speed and turn rate.

A QP the solver did not solve (``converged`` False, a non-finite answer, or an exception in a
third-party backend) is handled by the scenario's ``solver.on_failure`` policy, and every use
is recorded in ``SolveRecord.policy`` and counted (``ClosedLoop.policy_uses``):

``abort`` (default)
    Stop: ``step`` raises ``SolverFailed`` naming the robot, the step and the solver's status.
    Its ``record`` is the failed step as far as it went (every robot's state at the start of
    the step; the failing robot's solver report with policy ``"abort"``; robots after it in
    control order, whose QPs were not solved, with status ``"skipped"`` and policy ``""``
    (``converged`` False, 0 iterations, NaN residual, 0 solve time: no solver ran for them, so
    the log summary, its solver statistics and ``/events`` leave them out and ``abort`` is
    counted once); torques are the previous ones, nothing of the step applied).
``hold``
    Apply the previous torques (``MPCController.hold``) and go on; policy ``"hold"``.
``{fallback: NAME, options, then}``
    Solve the same QP with solver NAME (one instance per robot, warm-started like the
    primary); its answer is applied and recorded (status, iterations, residual; the solve
    time is both solvers'), policy ``"fallback:NAME"``. If the fallback fails too, ``then``
    (``abort`` or ``hold``) decides.

Numerical guards: a non-finite state, reference, QP entry or torque raises ``NonFiniteValue``
naming the robot and the step, before anything non-finite is applied or logged.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from solvers import (
    QP,
    Result,
    Solver,
    SolverUnavailable,
    UnknownSolver,
    get_solver,
    registered_solvers,
)
from solvers.sdn import SDNSolver

from . import formation
from .errors import NonFiniteValue, SolverFailed, SolverSetupError
from .mpc import MPCController, MPCSettings, Prediction, nominal_increments
from .records import RobotStep, SolveRecord, StepRecord
from .robot import INPUT_SIZE, RobotParams, step
from .rollout import plant_steps, step_qps
from .scenario import FallbackPolicy, Scenario

SLACK_TOLERANCE = 1e-9
"""A soft output limit counts as exceeded when its slack is above this (m or rad)."""

_STATE_NAMES = ("x", "y", "psi", "u", "omega")


@dataclass
class _Agent:
    name: str
    params: RobotParams
    controller: MPCController
    solver: Solver
    fallback: Solver | None
    state: np.ndarray
    previous_pose: np.ndarray
    leader: str | None
    distance: float
    angle: float


class ClosedLoop:
    """Runs a scenario step by step.

    Parameters
    ----------
    scenario : Scenario
    solver : str, optional
        Solver name; defaults to the scenario's.
    solver_options : dict, optional
        Solver options; defaults to the scenario's (only when the solver is the scenario's).
    on_qp : callable, optional
        Called as ``on_qp(robot_name, step, qp, result)`` after each QP is solved by the
        primary solver, before the failure policy or the answer is applied (``formcli
        compare`` solves the same QP with other solvers there).
    on_failure : {"abort", "hold", "apply"} or FallbackPolicy, optional
        Overrides the scenario's ``solver.on_failure``. ``"apply"`` (for comparisons only,
        not a scenario value) applies an answer that did not converge, as long as it is
        finite, and records policy ``"apply"``.

    Raises
    ------
    SolverSetupError
        A solver (or the fallback) is unknown, not installed, or rejects its options.
    """

    def __init__(
        self,
        scenario: Scenario,
        solver: str | None = None,
        solver_options: dict | None = None,
        on_qp: Callable[[str, int, QP, Result], None] | None = None,
        on_failure: str | FallbackPolicy | None = None,
    ) -> None:
        self.scenario = scenario
        self.solver_name = solver or scenario.solver.name
        from_file = solver is None or solver == scenario.solver.name
        if solver_options is None:
            solver_options = dict(scenario.solver.options) if from_file else {}
        self.solver_options = solver_options
        self.on_qp = on_qp
        self.on_failure = scenario.solver.on_failure if on_failure is None else on_failure
        fallback = self.on_failure if isinstance(self.on_failure, FallbackPolicy) else None
        primary_locs = (("solver", "name"), ("solver", "options")) if from_file else (None, None)
        fallback_locs = (("solver", "on_failure", "fallback"), ("solver", "on_failure", "options"))
        primary = _solver_factory(self.solver_name, primary_locs[0])
        check_solver(self.solver_name, self.solver_options, *primary_locs, factory=primary)
        if fallback is not None:
            second = _solver_factory(fallback.fallback, fallback_locs[0])
            check_solver(fallback.fallback, dict(fallback.options), *fallback_locs, factory=second)
        self.policy_uses: Counter[str] = Counter()  # policy -> robot-steps it was used at
        self.failures: Counter[str] = Counter()  # primary solver status -> robot-steps
        self.slack_exceeded = 0  # robot-steps whose soft output limits were exceeded
        self.max_slack = 0.0  # largest slack applied (m or rad)
        self.dt = scenario.simulation.dt
        self.convention = scenario.formation.convention
        settings = scenario.mpc.settings()
        self.horizon = settings.horizon
        self.agents: list[_Agent] = []
        for robot in scenario.control_order():
            follower = scenario.follower(robot.name)
            state = robot.initial_state.vector()
            self.agents.append(
                _Agent(
                    name=robot.name,
                    params=robot.params(),
                    controller=MPCController(
                        robot.params(), settings, self.dt, np.array(robot.initial_torque)
                    ),
                    # one solver per robot: a backend may keep its set-up between steps
                    solver=_make_solver(
                        self.solver_name, self.solver_options, *primary_locs, factory=primary
                    ),
                    fallback=None
                    if fallback is None
                    else _make_solver(
                        fallback.fallback, dict(fallback.options), *fallback_locs, factory=second
                    ),
                    state=state,
                    previous_pose=state[:3].copy(),
                    leader=None if follower is None else follower.leader,
                    distance=np.nan if follower is None else follower.distance,
                    angle=np.nan if follower is None else np.deg2rad(follower.angle_deg),
                )
            )
        self._by_name = {a.name: a for a in self.agents}
        self.k = 0
        self._table = scenario.leader_reference.pose_table(
            np.arange(scenario.simulation.steps + self.horizon + 1) * self.dt
        )
        self._batch = _Batch.make(self.agents, settings, self.convention)

    def references(self, agent: _Agent) -> tuple[np.ndarray, np.ndarray]:
        """``(now, horizon)``: the pose to be at now (3,) and over steps k+1..k+N (N, 3)."""
        if agent.leader is None:
            poses = self._leader_poses()
            return poses[0], poses[1:]
        leader = self._by_name[agent.leader]
        now = leader.state[:3]
        if self.k == 0:
            previous = _pose_before(now, agent.state[3], agent.state[4], self.dt)
        else:
            previous = leader.previous_pose
        return formation.follower_references(
            now, previous, self.dt, self.horizon, agent.distance, agent.angle, self.convention
        )

    def _leader_poses(self) -> np.ndarray:
        """The root leader's reference poses at steps k..k+N, (N + 1, 3)."""
        end = self.k + self.horizon + 1
        reference = self.scenario.leader_reference
        if self._table is not None and end > len(self._table):  # run past the duration
            self._table = reference.pose_table(np.arange(2 * end) * self.dt)
        if self._table is None:
            return reference.poses((self.k + np.arange(self.horizon + 1)) * self.dt)
        return self._table[self.k : end]

    @property
    def policy_name(self) -> str:
        """The failure policy in force: ``"abort"``, ``"hold"``, ``"fallback:NAME"``..."""
        policy = self.on_failure
        return f"fallback:{policy.fallback}" if isinstance(policy, FallbackPolicy) else policy

    def summary(self) -> dict:
        """Failure-policy and soft-limit counts of the steps so far (JSON-able)."""
        return {
            "on_failure": self.policy_name,
            "policy_uses": dict(sorted(self.policy_uses.items())),
            "solver_failures": dict(sorted(self.failures.items())),
            "soft_output_limits_exceeded": self.slack_exceeded,
            "max_slack": self.max_slack,
        }

    def step(self) -> StepRecord:
        """Solve every robot's QP, apply the torques, advance the plants one sample.

        Raises
        ------
        SolverFailed
            A QP was not solved and the policy is ``abort`` (or the fallback failed too).
        NonFiniteValue
            A state, reference, QP entry or torque is not finite.
        """
        if self._batch is not None:
            record = self._step_batched(self._batch)
            if record is not None:
                return record
        records = []
        torques = []
        for index, agent in enumerate(self.agents):
            self._guard(agent, "state", agent.state, _STATE_NAMES)
            reference_now, reference = self.references(agent)
            self._guard(agent, "reference", reference, ("x", "y", "psi"))
            try:
                with np.errstate(over="ignore", invalid="ignore"):  # guarded just below
                    prediction = agent.controller.prepare(agent.state, reference)
            except (ValueError, FloatingPointError) as exc:  # QP() refuses non-finite entries
                raise NonFiniteValue(
                    f"{self._where(agent)}: its QP has entries that are not finite numbers "
                    f"({exc}) at the state {_show(agent.state, _STATE_NAMES)}; the run stops "
                    "here. Check the robot's constants, initial state and the MPC weights.",
                    agent.name,
                    self.k,
                ) from None
            result = _solve(agent.solver, prediction, agent)
            torques.append(self._conclude(agent, index, prediction, result, reference_now, records))
        record = StepRecord(index=self.k, time=self.k * self.dt, robots=tuple(records))
        for agent, tau in zip(self.agents, torques, strict=True):
            agent.previous_pose = agent.state[:3].copy()
            with np.errstate(over="ignore", invalid="ignore"):  # guarded at the next step
                agent.state = step(agent.params, agent.state, tau, self.dt)
        self.k += 1
        return record

    def _step_batched(self, batch: _Batch) -> StepRecord | None:
        """``step`` with every robot's QP built in one compiled call (and, for the SDN,
        solved in one), then concluded robot by robot in control order as ``step`` does.

        Every QP of step k depends on the states measured at k only, so building (and
        solving) them all first changes no number. Returns None, having changed nothing,
        when a state, reference or QP entry is not finite: ``step``'s own path then raises
        for the right robot, after concluding the robots before it.
        """
        agents = self.agents
        states = np.array([a.state for a in agents], dtype=float)
        controllers = [a.controller for a in agents]
        u_prev = np.array([ctl.u_prev for ctl in controllers], dtype=float)
        plans = np.array([ctl.plan for ctl in controllers], dtype=float)
        du0 = nominal_increments(plans, controllers[0].settings.linearise)
        references = batch.references
        for index in batch.roots:
            references[index] = self._leader_poses()
        previous = None if self.k == 0 else np.array([a.previous_pose for a in agents])
        formation.step_references(
            states,
            batch.no_previous if previous is None else previous,
            batch.leaders,
            batch.distances,
            batch.angles,
            batch.offset,
            previous is None,
            self.dt,
            references,
        )
        W, c, lower, upper, y0, Phi, finite = step_qps(
            batch.consts, self.dt, states, u_prev, du0, references, *batch.cost_and_bounds
        )
        if not finite:
            return None
        results = self._solve_batched(batch, W, c, lower, upper)
        measured = formation.step_measures(states, batch.leaders, batch.offset).tolist()
        records: list[RobotStep] = []
        torques = np.empty((len(agents), 2))
        for index, agent in enumerate(agents):
            qp = QP.trusted(W[index], c[index], batch.E, lower[index], upper[index])
            prediction = Prediction(qp, du0[index], y0[index], Phi[index])
            result = _solve(agent.solver, prediction, agent) if results is None else results[index]
            reference_now = references[index, 0].copy()
            torques[index] = self._conclude(
                agent, index, prediction, result, reference_now, records, measured[index]
            )
        record = StepRecord(index=self.k, time=self.k * self.dt, robots=tuple(records))
        new_states = plant_steps(batch.consts, states, torques, self.dt)
        for index, agent in enumerate(agents):
            agent.previous_pose = states[index, :3]
            agent.state = new_states[index]
        self.k += 1
        return record

    def _solve_batched(
        self, batch: _Batch, W: np.ndarray, c: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> list[Result] | None:
        """Every robot's SDN result in one call, or None when the robots' solvers are not
        plain SDN solvers of one configuration (they then solve one by one)."""
        solvers = [a.solver for a in self.agents]
        if not batch.sdn or any("solve" in vars(s) for s in solvers):
            return None  # (a solve replaced on an instance, as tests do, must be called)
        z0 = np.zeros(lower.shape)
        for index, agent in enumerate(self.agents):
            last = agent.controller.last_result  # the warm start of ``_warm``
            if last is not None and last.z.shape == z0.shape[1:] and _finite(last.z):
                z0[index] = last.z
        return solvers[0].solve_stacked(W, c, batch.E_stack, lower, upper, z0)

    def _conclude(
        self,
        agent: _Agent,
        index: int,
        prediction: Prediction,
        result: Result,
        reference_now: np.ndarray,
        records: list[RobotStep],
        measured: list[float] | None = None,
    ) -> np.ndarray:
        """Hook, failure policy, torque guard and counts of one solved robot; appends its
        record and returns its torques (2,). ``measured``: its formation distance and angle
        when already computed."""
        if self.on_qp is not None:
            self.on_qp(agent.name, self.k, prediction.qp, result)
        policy = ""
        if _usable(result, prediction):
            tau = agent.controller.apply(prediction, result)
        else:
            tau, result, policy = self._on_failure(agent, prediction, result, index, records)
        self._guard(agent, "torque", tau, ("tau_r", "tau_l"))
        if policy:
            self.policy_uses[policy] += 1
        if policy in ("", "apply") or policy.startswith("fallback:"):
            self._count_slack(prediction, result)
        records.append(self._record(agent, tau, reference_now, result, policy, measured))
        return tau

    def _on_failure(
        self,
        agent: _Agent,
        prediction: Prediction,
        result: Result,
        index: int,
        records: list[RobotStep],
    ) -> tuple[np.ndarray, Result, str]:
        """Apply the failure policy to a QP the primary solver did not solve."""
        self.failures[result.status] += 1
        action = self.on_failure
        failed = f"{self.solver_name} did not solve the QP ({_report(result)})"
        if isinstance(action, FallbackPolicy):
            second = _solve(agent.fallback, prediction, agent)
            second.solve_time += result.solve_time
            if _usable(second, prediction):
                tau = agent.controller.apply(prediction, second)
                return tau, second, f"fallback:{action.fallback}"
            self.policy_uses[f"fallback:{action.fallback} failed"] += 1
            failed += f", nor did the fallback {action.fallback} ({_report(second)})"
            result, action = second, action.then
        if action == "hold":
            return agent.controller.hold(), result, "hold"
        if action == "apply" and np.all(np.isfinite(prediction.increments(result))):
            return agent.controller.apply(prediction, result), result, "apply"
        self.policy_uses["abort"] += 1
        hint = (
            " Let the run go on with solver.on_failure: hold or {fallback: osqp}."
            if not isinstance(self.on_failure, FallbackPolicy)
            else ""
        )
        limits = agent.controller.settings
        has_output_limits = np.any(np.isfinite(limits.y_min) | np.isfinite(limits.y_max))
        if has_output_limits and "infeasible" in result.status:
            hint += (
                " The constraints cannot all be met at this step: mpc.soft_output_limits "
                "{penalty: ...} keeps the QP feasible when the output limits conflict."
            )
        abort_record = self._record(
            agent, agent.controller.u_prev.copy(), self.references(agent)[0], result, "abort"
        )
        rest = [self._skipped(other) for other in self.agents[index + 1 :]]
        raise SolverFailed(
            f"{self._where(agent)}: {failed}; solver.on_failure is abort, so the run stops "
            f"and nothing of this step is applied.{hint}",
            agent.name,
            self.k,
            StepRecord(index=self.k, time=self.k * self.dt, robots=(*records, abort_record, *rest)),
        )

    def _skipped(self, agent: _Agent) -> RobotStep:
        """The record of a robot whose QP an abort before it left unsolved.

        Status ``"skipped"`` and no policy: the policy was used by the robot that failed.
        """
        skipped = Result(
            x=np.zeros(0),
            z=np.zeros(0),
            converged=False,
            status="skipped",
            iterations=0,
            residual=float("nan"),
            solve_time=0.0,
        )
        return self._record(
            agent, agent.controller.u_prev.copy(), self.references(agent)[0], skipped
        )

    def _count_slack(self, prediction: Prediction, result: Result) -> None:
        slack = prediction.slack(result)
        if slack.size:
            largest = float(np.max(slack))
            self.max_slack = max(self.max_slack, largest)
            if largest > SLACK_TOLERANCE:
                self.slack_exceeded += 1

    def _where(self, agent: _Agent) -> str:
        return f"step {self.k} (t = {self.k * self.dt:g} s), robot '{agent.name}'"

    def _guard(self, agent: _Agent, what: str, values: np.ndarray, names: tuple[str, ...]) -> None:
        if _finite(values):
            return
        shown = _show(values, names) if np.ndim(values) == 1 else "(over the horizon)"
        raise NonFiniteValue(
            f"{self._where(agent)}: its {what} is not finite {shown}; the run stops here. "
            "Check the robot's constants, initial state and the MPC weights and limits.",
            agent.name,
            self.k,
        )

    def run(self, steps: int | None = None) -> Iterator[StepRecord]:
        """Yield a record per step for ``steps`` steps (default: the scenario's duration)."""
        total = self.scenario.simulation.steps if steps is None else steps
        for _ in range(total):
            yield self.step()

    def _record(
        self,
        agent: _Agent,
        tau: np.ndarray,
        reference: np.ndarray,
        result: Result,
        policy: str = "",
        measured: list[float] | None = None,
    ) -> RobotStep:
        if measured is not None:
            distance, angle = measured
        elif agent.leader is None:
            distance = angle = np.nan
        else:
            leader_pose = self._by_name[agent.leader].state[:3]
            distance, angle = formation.measure(leader_pose, agent.state[:3], self.convention)
        return RobotStep(
            name=agent.name,
            state=agent.state.copy(),
            torque=tau.copy(),
            reference=np.asarray(reference, dtype=float).copy(),
            distance=distance,
            desired_distance=agent.distance,
            angle=angle,
            desired_angle=agent.angle,
            solve=SolveRecord(
                status=result.status,
                converged=result.converged,
                iterations=result.iterations,
                residual=result.residual,
                solve_time=result.solve_time,
                policy=policy,
            ),
        )


def _solver_factory(name: str, name_loc: tuple | None) -> Callable[..., Solver]:
    """What ``get_solver(name, **options)`` calls, looked up once: the lookup scans the
    installed packages' entry points, milliseconds that every instance would pay again."""
    try:
        entries = registered_solvers()
        if name not in entries:
            get_solver(name)  # raises UnknownSolver with the registry's message
        return entries[name].load()
    except (UnknownSolver, SolverUnavailable) as exc:
        raise SolverSetupError(str(exc), name_loc) from None


def _make_solver(
    name: str,
    options: dict,
    name_loc: tuple | None,
    options_loc: tuple | None,
    factory: Callable[..., Solver] | None = None,
) -> Solver:
    try:
        return get_solver(name, **options) if factory is None else factory(**options)
    except (UnknownSolver, SolverUnavailable) as exc:
        raise SolverSetupError(str(exc), name_loc) from None
    except (TypeError, ValueError) as exc:  # options the backend rejects
        message = f"solver '{name}' rejects these options ({exc})"
        raise SolverSetupError(message, options_loc) from None
    except Exception as exc:  # a broken third-party backend: not a crash either
        message = f"solver '{name}' cannot be created ({type(exc).__name__}: {exc})"
        raise SolverSetupError(message, name_loc) from None


#: A one-variable QP that any solver must solve (x = 0.5).
PROBE_QP = QP(W=np.eye(1), c=np.array([-1.0]), E=np.eye(1), l=np.array([-1.0]), h=np.array([1.0]))


def check_solver(
    name: str,
    options: dict,
    name_loc: tuple | None = None,
    options_loc: tuple | None = None,
    factory: Callable[..., Solver] | None = None,
) -> None:
    """Make a solver and solve :data:`PROBE_QP` with it, in an instance of its own: some
    backends only read their options when they first solve. ``factory``, when given, is the
    registry's factory of ``name`` (``get_solver`` looks it up otherwise).

    Raises
    ------
    SolverSetupError
        Unknown or unavailable solver, or options it rejects (now or at its first solve).
    """
    solver = _make_solver(name, options, name_loc, options_loc, factory)
    if getattr(solver, "checks_options_when_made", False):
        return
    try:
        solver.solve(PROBE_QP)
    except Exception as exc:
        message = f"solver '{name}' fails on a one-variable QP with these options ({exc})"
        raise SolverSetupError(message, options_loc) from None


def _solve(solver: Solver | None, prediction: Prediction, agent: _Agent) -> Result:
    """The solver's result; an exception inside a backend is a failed result, not a crash."""
    qp = prediction.qp
    if solver is None:  # pragma: no cover - a fallback policy always has its solver
        raise RuntimeError(f"robot '{agent.name}' has no fallback solver")
    try:
        return solver.solve(qp, warm_start=_warm(agent, prediction, solver))
    except Exception as exc:  # a third-party backend's bug must not lose the run
        text = f"{type(exc).__name__}: {exc}"
        return Result(
            x=np.full(qp.n, np.nan),
            z=np.full(qp.p, np.nan),
            converged=False,
            status=f"error ({text[:200]})",
            iterations=0,
            residual=float("inf"),
            solve_time=0.0,
        )


def _usable(result: Result, prediction: Prediction) -> bool:
    x = np.asarray(result.x)
    return bool(result.converged) and x.shape == (prediction.qp.n,) and _finite(x)


def _finite(values: np.ndarray) -> bool:
    """Every entry finite: a NaN or an infinity makes the sum non-finite (and an overflowing
    sum of finite entries is caught by the second test)."""
    values = np.asarray(values)
    return math.isfinite(np.add.reduce(values, axis=None)) or bool(np.all(np.isfinite(values)))


def _report(result: Result) -> str:
    return (
        f"status {result.status}, residual {result.residual:.3g} after {result.iterations} "
        "iterations"
    )


def _show(values: np.ndarray, names: tuple[str, ...]) -> str:
    return "(" + ", ".join(f"{n} = {v:g}" for n, v in zip(names, values, strict=False)) + ")"


def _pose_before(pose: np.ndarray, speed: float, turn_rate: float, dt: float) -> np.ndarray:
    """The pose (3,) one sample before ``pose`` for a robot at ``speed`` and ``turn_rate``."""
    psi = pose[2] - dt * turn_rate
    return np.array([pose[0] - dt * speed * np.cos(psi), pose[1] - dt * speed * np.sin(psi), psi])


def _warm(agent: _Agent, prediction: Prediction, solver: Solver) -> Result | None:
    last = agent.controller.last_result
    if last is None or not solver.supports_warm_start:
        return None
    # The new QP's v is measured against the shifted plan, so the old solution maps to zero
    # change; its multipliers are the useful part of the warm start.
    if last.z.shape != (prediction.qp.p,) or not np.all(np.isfinite(last.z)):
        return None
    return _WarmStart(np.zeros(prediction.qp.n), last.z)


@dataclass(frozen=True)
class _WarmStart:
    x: np.ndarray
    z: np.ndarray


@dataclass
class _Batch:
    """What ``ClosedLoop._step_batched`` needs that does not change between steps."""

    consts: np.ndarray  # (R, 4): mass, wheel radius, half axle, inertia
    leaders: np.ndarray  # (R,) index of each robot's leader, -1 for a root leader
    roots: list[int]  # indices of the root leaders
    distances: np.ndarray  # (R,) m
    angles: np.ndarray  # (R,) rad
    offset: float  # rad, formation.offset_angle
    cost_and_bounds: tuple  # the trailing arguments of rollout.step_qps
    E: np.ndarray  # (p, n), the settings' static_E, shared by every QP
    E_stack: np.ndarray  # (R, p, n)
    sdn: bool  # every robot's solver is an "implicit" SDN of one configuration
    references: np.ndarray  # (R, N + 1, 3), rewritten at every step
    no_previous: np.ndarray  # (R, 3), stands for the previous poses at step 0

    @classmethod
    def make(cls, agents: list[_Agent], settings: MPCSettings, convention: str) -> _Batch | None:
        """The batch of ``agents``, or None when their QPs have output rows (``E`` then
        changes at every step)."""
        d = settings.derived
        if d["y_rows"] or d["soft"].size:
            return None
        index = {a.name: i for i, a in enumerate(agents)}
        count, n = len(agents), settings.control_horizon * INPUT_SIZE
        first = agents[0].solver
        sdn = all(
            type(a.solver) is SDNSolver
            and a.solver.method == "implicit"
            and a.solver.options == first.options
            for a in agents
        )
        bounds = np.array([*d["tau_bounds"], *d["dtau_bounds"]], dtype=float).reshape(4, n)
        E = d["static_E"]
        return cls(
            consts=np.array(
                [
                    [a.params.mass, a.params.wheel_radius, a.params.half_axle, a.params.inertia]
                    for a in agents
                ],
                dtype=float,
            ),
            leaders=np.array([-1 if a.leader is None else index[a.leader] for a in agents]),
            roots=[i for i, a in enumerate(agents) if a.leader is None],
            distances=np.array([a.distance for a in agents], dtype=float),
            angles=np.array([a.angle for a in agents], dtype=float),
            offset=formation.offset_angle(convention),
            cost_and_bounds=(d["q_diag"], d["r_diag"], bounds, d["tau_rows"], d["dtau_rows"]),
            E=E,
            E_stack=np.ascontiguousarray(np.broadcast_to(E, (count, *E.shape)), dtype=float),
            sdn=sdn,
            references=np.empty((count, settings.horizon + 1, 3)),
            no_previous=np.zeros((count, 3)),
        )
