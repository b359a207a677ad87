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

Safety penalty: a QP whose answer uses a safety slack (``avoidance``) is solved again, by
its robot's solver, with the slacks' L1 penalty ``PENALTY_STEP`` times larger at a time up to
``safety.max_penalty``, while the slack stays in use and the solver converges; the answer of
the largest penalty that converged is applied and recorded (``_raise_penalties``).

Numerical guards: a non-finite state, reference, QP entry or torque raises ``NonFiniteValue``
naming the robot and the step, before anything non-finite is applied or logged.

Perturbations (``formcli.loop.perturbations``: measurement noise, torque disturbances, a plant
that differs from the model), when the scenario has any: the MPC and the references see the
measured states, the plants step with their own constants and the disturbed torques; the
records keep the true states and the commanded torques.

One step path for every scenario and solver: the references of every robot come from one
compiled call (``formation.step_references``), their QPs from another (``mpc.predict_many``,
which also builds a single robot's QP), the SDN solves them in one call when every robot has
the same plain SDN (``SDNSolver.solve_stacked``, else each robot's solver in turn), each robot
is then concluded in control order, and every plant steps (``rollout.plant_steps``). Every QP
of step k depends on the states measured at k only, so building and solving them together
changes no number.
"""

from __future__ import annotations

import itertools
import math
import operator
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from formcli.errors import NonFiniteValue, SolverFailed, counted
from formcli.loop.perturbations import perturbations
from formcli.loop.schedule import Schedule, Slot
from formcli.model import formation
from formcli.model.avoidance import FleetSafety
from formcli.model.held_rows import HeldRow, HeldRows
from formcli.model.mpc import (
    MPCController,
    MPCSettings,
    Prediction,
    Predictions,
    StepQPs,
    nominal_increments,
    predict_many,
)
from formcli.model.robot import INPUT_SIZE, RobotParams
from formcli.model.rollout import plan_poses, plant_steps, shifted_plans
from formcli.records import FleetArrays, RobotStep, RobotSteps, SolveRecord, StepRecord
from formcli.scenario import FallbackPolicy, Scenario
from formcli.scenario.checks import PENALTY_STEP
from formcli.solvers import QP, Result, ResultBatch, Solver
from formcli.solvers.registry import check_solver, make_solver, solver_factory
from formcli.solvers.sdn import SDNSolver

SLACK_TOLERANCE = 1e-9
"""A soft output limit counts as exceeded when its slack is above this (m or rad)."""

SLACK_PROGRESS = 0.5
"""A QP's safety penalty is raised again only while the last raise at least halved its
largest safety slack: a slack that stays is a row the plan cannot meet, not a penalty below
its multipliers, and a larger penalty then only worsens the QP's scaling."""

_STATE_NAMES = ("x", "y", "psi", "u", "omega")


def suggested_fallback(failed: str) -> str:
    """The fallback solver an abort suggests after solver ``failed`` did not solve a QP.

    OSQP (the reference, a core dependency, an ADMM method unlike the SDN's network), unless
    OSQP is the one that failed: then the SDN, built in and of another method, so that the
    advice is never to solve the QP again with the solver that just failed on it.
    """
    return "sdn" if failed == "osqp" else "osqp"


@dataclass
class _Agent:
    name: str
    params: RobotParams
    controller: MPCController
    solver: Solver
    fallback: Solver | None
    # (5,), and (3,) as its followers measured it one sample before: once the loop steps,
    # rows of its arrays (``HeldRows``); set, the agent's own
    state: np.ndarray = HeldRow()  # type: ignore[assignment]
    previous_pose: np.ndarray = HeldRow()  # type: ignore[assignment]
    leader: str | None
    distance: float
    angle: float
    mode: str = "rigid"  # formation.followers[].mode: "rigid" or "trail"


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
        primary = solver_factory(self.solver_name, primary_locs[0])
        check_solver(self.solver_name, self.solver_options, *primary_locs, factory=primary)
        if fallback is not None:
            second = solver_factory(fallback.fallback, fallback_locs[0])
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
        order = list(scenario.control_order())
        followers = scenario.followers_by_name()
        for robot in order:
            follower = followers.get(robot.name)
            state = robot.initial_state.vector()
            self.agents.append(
                _Agent(
                    name=robot.name,
                    params=robot.params(),
                    controller=MPCController(
                        robot.params(), settings, self.dt, np.array(robot.initial_torque)
                    ),
                    # one solver per robot: a backend may keep its set-up between steps
                    solver=make_solver(
                        self.solver_name, self.solver_options, *primary_locs, factory=primary
                    ),
                    fallback=None
                    if fallback is None
                    else make_solver(
                        fallback.fallback, dict(fallback.options), *fallback_locs, factory=second
                    ),
                    state=state,
                    previous_pose=state[:3].copy(),
                    leader=None if follower is None else follower.leader,
                    distance=np.nan if follower is None else follower.distance,
                    angle=np.nan if follower is None else np.deg2rad(follower.angle_deg),
                    mode="rigid" if follower is None else follower.mode,
                )
            )
        self._names = tuple(agent.name for agent in self.agents)  # (StepRecord.fleet)
        # (R, N, 2) positions each robot's last applied plan predicted (m), where it has one
        self._plans_xy = np.zeros((len(self.agents), self.horizon, 2))
        self._has_plan = np.zeros(len(self.agents), dtype=bool)
        # the agents' and controllers' values held as rows of the fleet's arrays
        controllers = [agent.controller for agent in self.agents]
        self._held = {
            "state": HeldRows(self.agents, "state"),
            "previous_pose": HeldRows(self.agents, "previous_pose"),
            "u_prev": HeldRows(controllers, "u_prev"),
            "plan": HeldRows(controllers, "plan"),
            "last_result": HeldRows(controllers, "last_result"),
        }
        self.k = 0
        self.schedule = Schedule(scenario)
        if self.schedule.changes_formation:
            self._take(self.schedule.start({a.name: a.state for a in self.agents}))
        self._safety = FleetSafety.make(
            scenario,
            order,
            settings.horizon,
            settings.derived["starts"],
            self.dt,
        )
        self.safety_slack_uses: Counter[str] = Counter()  # slack group -> robot-steps in use
        self.max_safety_slack: dict[str, float] = dict.fromkeys(self._safety.kinds, 0.0)
        self._penalty_range = scenario.safety.penalty_range()
        self.penalty_raises = 0  # robot-steps whose QP was solved again with a larger penalty
        self.max_penalty_used = self._penalty_range[0]
        # each root leader's reference and its pose table (None: poses per window)
        self._root_references = {
            index: scenario.reference_of(agent.name)
            for index, agent in enumerate(self.agents)
            if agent.leader is None
        }
        self._held_headings: dict[int, float] = {}  # re-aimed goals' headings (Goal.reaimed)
        # (read once: a pydantic model without the field answers getattr through an
        # AttributeError raised and caught, 3 us a step)
        self._reaims = {
            index: bool(getattr(reference, "reaim", False))
            for index, reference in self._root_references.items()
        }
        self._tables = {
            index: reference.pose_table(
                np.arange(scenario.simulation.steps + self.horizon + 1) * self.dt
            )
            for index, reference in self._root_references.items()
        }
        shape = scenario.formation
        staged = (
            shape.information == "plan"
            or shape.approach is not None
            or shape.slot_heading == "travel"
            or settings.sqp_iterations > 1
        )
        self._fleet = _Fleet.make(self.agents, settings, self.convention, staged)
        self._perturb = perturbations(scenario, order)
        self._trail = _Trail.make(self.agents, self._fleet, self.convention, scenario)
        self._plant_consts = (
            self._fleet.consts if self._perturb is None else self._perturb.plant_consts
        )

    def references(self) -> np.ndarray:
        """Every robot's references of step k, (R, N + 1, 3) in control order: row 0 the pose
        to be at now, rows 1..N the poses to track over steps k+1..k+N."""
        return self._references(np.array([a.state for a in self.agents], dtype=float))

    def _previous_poses(self) -> np.ndarray:
        """Every robot's ``previous_pose``, (R, 3): the rows ``step`` handed out, stacked."""
        return self._held["previous_pose"].stacked()

    def _references(self, states: np.ndarray) -> np.ndarray:
        fleet = self._fleet
        out = np.empty((len(self.agents), self.horizon + 1, 3))
        for index in fleet.roots:
            out[index] = self._leader_poses(index)
        first = self.k == 0
        formation.step_references(
            states,
            fleet.no_previous if first else self._previous_poses(),
            fleet.leaders,
            fleet.distances,
            fleet.angles,
            fleet.offset,
            first,
            self.dt,
            out,
        )
        trail = self._trail
        replanned = fleet.levels is not None and self.scenario.formation.information == "plan"
        if trail is not None and not replanned:
            # on the leaders' extrapolated paths (with ``information: plan`` ``_solve_levels``
            # puts every follower on its leader's plan of the step instead)
            ahead = np.empty_like(out)
            formation.step_references(
                states,
                fleet.no_previous if first else self._previous_poses(),
                fleet.leaders,
                np.zeros(len(self.agents)),
                fleet.angles,
                fleet.offset,
                first,
                self.dt,
                ahead,
            )
            for b in trail.followers:
                out[b] = trail.references(b, fleet.leaders[b], ahead[b])
        return out

    def _leader_poses(self, index: int) -> np.ndarray:
        """Root leader ``index``'s reference poses at steps k..k+N, (N + 1, 3)."""
        end = self.k + self.horizon + 1
        reference = self._root_references[index]
        if self._reaims[index]:  # a goal drawn anew from where the robot is
            poses, self._held_headings[index] = reference.reaimed(
                np.asarray(self.agents[index].state[:2], dtype=float),
                self._held_headings.get(index),
                np.arange(self.horizon + 1) * self.dt,
            )
            return poses
        table = self._tables[index]
        if table is not None and end > len(table):  # run past the duration
            table = self._tables[index] = reference.pose_table(np.arange(2 * end) * self.dt)
        if table is None:
            return reference.poses((self.k + np.arange(self.horizon + 1)) * self.dt)
        return table[self.k : end]

    @property
    def policy_name(self) -> str:
        """The failure policy in force: ``"abort"``, ``"hold"``, ``"fallback:NAME"``..."""
        policy = self.on_failure
        return f"fallback:{policy.fallback}" if isinstance(policy, FallbackPolicy) else policy

    def summary(self) -> dict:
        """Failure-policy and soft-limit counts of the steps so far, and the perturbations
        when the scenario has any (JSON-able)."""
        summary = {
            "on_failure": self.policy_name,
            "policy_uses": dict(sorted(self.policy_uses.items())),
            "solver_failures": dict(sorted(self.failures.items())),
            "soft_output_limits_exceeded": self.slack_exceeded,
            "max_slack": self.max_slack,
            "safety_penalty": {
                "raised_robot_steps": self.penalty_raises,
                "max_used": self.max_penalty_used,
            },
            "safety_slack": {
                kind: {
                    "robot_steps": self.safety_slack_uses[kind],
                    "max": self.max_safety_slack.get(kind, 0.0),
                }
                for kind in self._safety.kinds
            },
        }
        if self._perturb is not None:
            summary["perturbations"] = self._perturb.summary()
        return summary

    def step(self) -> StepRecord:
        """Solve every robot's QP, apply the torques, advance the plants one sample.

        Every QP of step k depends on the states measured at k only, so all are built in one
        compiled call (``mpc.predict_many``) and, when every robot has the same SDN, solved in
        one (``SDNSolver.solve_stacked``); then each robot is concluded in control order
        (hook, failure policy, guards, record) and every plant takes its step.

        Raises
        ------
        SolverFailed
            A QP was not solved and the policy is ``abort`` (or the fallback failed too).
        NonFiniteValue
            A state, reference, QP entry or torque is not finite; the robots before it in
            control order are concluded first, and nothing of the step is applied.
        """
        agents, fleet, held = self.agents, self._fleet, self._held
        states = held["state"].stacked()
        events, slots = self._change_formation(states)
        own, seen = (states, states) if self._perturb is None else self._perturb.measure(states)
        references = self._references(seen)
        u_prev = held["u_prev"].stacked()
        plans = held["plan"].stacked()
        du0 = nominal_increments(plans, fleet.settings.linearise, fleet.settings.shift)
        predicted = self._predicted_positions(own)
        if fleet.levels is None:  # every reference is known before any QP is solved
            safety = self._safety.step(self.k, own[:, :2], predicted, np.arange(len(agents)))
            qps = predict_many(
                fleet.consts, fleet.settings, self.dt, own, u_prev, du0, references, safety
            )
            finite, shown = qps.finite, references
            ready = len(agents) if finite.all() else int(np.argmin(finite))
            qps, results = self._raise_penalties(qps, np.arange(ready), self._solve(qps, ready))
            predictions = qps.predictions
        else:  # (the robots' own measurements, for their QPs and their leaders' plans)
            predictions, finite, results, shown = self._solve_levels(
                own, u_prev, du0, references, predicted
            )
            ready = len(agents) if finite.all() else int(np.argmin(finite))
        context = _StepContext(
            shown,
            formation.step_measures(states, fleet.leaders, fleet.offset),
            u_prev,
            self._desired(states, shown),
        )
        torques = np.empty((len(agents), INPUT_SIZE))
        stepped = qps if fleet.levels is None else None
        concluded = self._conclude_all(ready, predictions, results, context, states, stepped)
        arrays = None
        records: Sequence[RobotStep]
        if concluded is not None:
            records, torques[:ready], arrays = concluded
            if ready < len(agents):
                arrays, records = None, tuple(records)
        else:
            records = []
            for index in range(ready):
                prediction = predictions[index]
                torques[index] = self._conclude(index, prediction, results[index], context, records)
        if ready < len(agents):
            self._refuse(agents[ready], states[ready], references[ready], predictions[ready])
        record = StepRecord(
            index=self.k,
            time=self.k * self.dt,
            robots=records if isinstance(records, RobotSteps) else tuple(records),
            events=events,
            phase=self.schedule.phase,
            slots=slots,
            fleet=arrays,
        )
        applied = torques if self._perturb is None else self._perturb.applied(torques)
        held["state"].hand_out(plant_steps(self._plant_consts, states, applied, self.dt))
        held["previous_pose"].hand_out(seen[:, :3])
        if self._trail is not None:
            self._trail.record(seen)
        self.k += 1
        return record

    def _take(self, slots: list[Slot]) -> None:
        """Every follower's leader, distance, angle and mode from ``slots``."""
        by_name = {slot.name: slot for slot in slots}
        for agent in self.agents:
            slot = by_name.get(agent.name)
            if slot is not None:
                agent.leader, agent.distance, agent.angle = slot.leader, slot.distance, slot.angle
                agent.mode = slot.mode

    def _change_formation(
        self, states: np.ndarray
    ) -> tuple[tuple[str, ...], tuple[tuple[str, str, str], ...]]:
        """Begin the schedule's next phase when it is due at this step (the fleet's geometry,
        levels and trail followers follow). Returns the events of the step (the change, and
        the assignment at the start) and, when a formation was taken at this step, who took
        which slot: (robot, slot, the robot it follows) per follower (``StepRecord.slots``)."""
        schedule = self.schedule
        if not schedule.changes_formation:
            return (), ()
        root = self._fleet.roots[0]
        before = len(schedule.changes)
        if schedule.due(self.k, self.dt, states[root, :2]):
            poses = {a.name: states[i] for i, a in enumerate(self.agents)}
            self._take(schedule.advance(self.k, self.dt, poses))
            self._fleet.retake(self.agents)
            if self._trail is not None:
                self._trail.retake(self.agents, self._fleet, self.convention)
                self._trail.restart(states)
        changes = schedule.changes[before:] if self.k else schedule.changes
        if not changes:
            return (), ()
        leaders = {a.name: a.leader for a in self.agents}
        taken = tuple(
            (robot, slot, leaders[robot]) for slot, robot in changes[-1].assignment.items()
        )
        return tuple(change.message() for change in changes), taken

    def _desired(self, states: np.ndarray, shown: np.ndarray) -> np.ndarray:
        """Every robot's desired formation distance (m) and angle (rad) of the step: its
        slot's, fixed for a rigid follower; for a trail follower, those of its reference now
        (``shown[b, 0]``) measured from its leader as ``step_measures`` measures it."""
        out = np.column_stack((self._fleet.distances, self._fleet.angles))  # (the agents')
        if self._trail is not None:
            leaders, offset = self._fleet.leaders, self._fleet.offset
            for b in self._trail.followers:
                out[b] = formation.slot_measures(states[leaders[b], :3], shown[b, 0], offset)
        return out

    def _predicted_positions(self, states: np.ndarray) -> np.ndarray:
        """Every robot's positions at steps k+1..k+N as the others see them before it is
        solved, (R, N, 2): its last applied plan shifted by one step (the last position
        extrapolated) and moved to where it is now; at the first step, or after a plan was
        dropped, its current speed and heading held."""
        N, dt = self.horizon, self.dt
        out = np.empty((len(self.agents), N, 2))
        has, plans = self._has_plan, self._plans_xy
        if not has.all():
            x, y, psi, u = (states[~has, i, None] for i in range(4))
            ahead = np.arange(1, N + 1) * dt
            out[~has, :, 0] = x + u * np.cos(psi) * ahead
            out[~has, :, 1] = y + u * np.sin(psi) * ahead
        shifted_plans(plans, np.ascontiguousarray(states, dtype=float), has, out)
        return out

    def _solve_levels(
        self,
        states: np.ndarray,
        u_prev: np.ndarray,
        du0: np.ndarray,
        references: np.ndarray,
        predicted: np.ndarray,
    ) -> tuple[list[Prediction], np.ndarray, list[Result | None], np.ndarray]:
        """Every robot's QP and result of the step, level by level (a leader's level before its
        followers'), with the formation's references and the SQP iterations.

        ``references`` (R, N + 1, 3) are those of ``_references`` (the root's poses, the slots
        of the leaders' extrapolated poses); with ``information: plan`` a follower's are
        rebuilt from its leader's solved plan of this step; then ``slot_heading: travel`` and
        ``approach`` reshape them. With ``sqp_iterations > 1`` the QPs of a level are built
        again about their new plans until no torque of the level changes by more than
        ``sqp_tolerance`` (every QP of the level must have been solved). Returns the
        predictions and results in control order (None where a QP was not finite and so not
        solved), whether each QP was finite, and the references the records show (the slots,
        before the approach). ``predicted`` (R, N, 2): every robot's predicted positions for
        the separation rows (``_predicted_positions``); each level's are replaced by its plans
        of this step once it is solved, for the levels after it.
        """
        fleet, settings, scenario = self._fleet, self._fleet.settings, self.scenario.formation
        count = len(self.agents)
        predictions: list[Prediction | None] = [None] * count
        results: list[Result | None] = [None] * count
        finite = np.ones(count, dtype=bool)
        shown = references.copy()
        final = np.zeros(count, dtype=bool)  # robots whose ``predicted`` is this step's plan
        near = self._safety.nearest(states[:, :2])  # (every level's neighbours: found once)
        for level in fleet.levels:
            followers = level[fleet.leaders[level] >= 0]
            if followers.size:
                leads = fleet.leaders[followers]
                slots = references[followers]
                trail = self._trail
                on_path = (
                    np.zeros(len(followers), dtype=bool) if trail is None else trail.mask[followers]
                )
                if scenario.information == "plan":
                    plans = np.array([_planned_poses(predictions[i], results[i]) for i in leads])
                    slots = formation.plan_references(
                        states[leads, :3],
                        plans,
                        fleet.distances[followers],
                        fleet.angles[followers],
                        self.convention,
                    )
                    for j in np.flatnonzero(on_path):  # on the leader's travelled path and plan
                        ahead = np.concatenate([states[leads[j], None, :3], plans[j]])
                        slots[j] = trail.references(followers[j], leads[j], ahead)
                if scenario.slot_heading == "travel":
                    # (a trail slot's heading is its leader's there: already where it travels)
                    traveled = formation.travel_headings(slots, self.dt)
                    slots = np.where(on_path[:, None, None], slots, traveled)
                shown[followers] = slots
                approach = scenario.approach
                if approach is not None:
                    slots = formation.approach_references(
                        slots,
                        states[followers, :3],
                        self.dt,
                        approach.time_constant_s,
                        approach.beyond_m,
                        np.deg2rad(approach.max_angle_deg),
                        approach.min_speed_fraction,
                    )
                references[followers] = slots
            nominal = du0[level]
            warm = None
            safety = self._safety.step(self.k, states[:, :2], predicted, level, final, near)
            for iteration in range(settings.sqp_iterations):
                qps = predict_many(
                    fleet.consts[level],
                    settings,
                    self.dt,
                    states[level],
                    u_prev[level],
                    nominal,
                    references[level],
                    safety,
                )
                solved = self._solve_some(qps, level, warm)
                qps, solved = self._raise_penalties(qps, level, solved)
                if iteration + 1 == settings.sqp_iterations or not all(
                    r is not None and _usable(r, p)
                    for r, p in zip(solved, qps.predictions, strict=True)
                ):
                    break
                change = np.array(
                    [p.increments(r) for p, r in zip(qps.predictions, solved, strict=True)]
                )
                if np.max(np.abs(change)) <= settings.sqp_tolerance:
                    break
                nominal = nominal + change
                warm = solved
            for j, index in enumerate(level):
                predictions[index] = qps.predictions[j]
                results[index] = solved[j]
                finite[index] = qps.finite[j]
                if finite[index]:
                    predicted[index] = _planned_poses(qps.predictions[j], solved[j])[:, :2]
                    final[index] = True
        return predictions, finite, results, shown

    def _solve_some(
        self, qps: StepQPs, indices: np.ndarray, warm: list[Result] | None
    ) -> list[Result | None]:
        """The primary solver's results of the robots ``indices`` (their QPs ``qps``), None
        for a QP that is not finite; warm-started from ``warm`` (the last SQP iteration's)
        or the robots' last results."""
        agents = [self.agents[i] for i in indices]
        ok = np.flatnonzero(qps.finite)
        out: list[Result | None] = [None] * len(agents)
        if not ok.size:
            return out
        one_by_one = not self._fleet.sdn or _solve_replaced(agents)
        if one_by_one:
            for j in ok:
                last = None if warm is None else warm[j]
                out[j] = _solve(agents[j].solver, qps.predictions[j], agents[j], last)
            return out
        if not qps.same_shape(len(agents)):
            lasts = [agents[j].controller.last_result if warm is None else warm[j] for j in ok]
            solved = _solve_by_shape(agents[0].solver, [qps.predictions[j] for j in ok], lasts)
            for row, result in zip(ok, solved, strict=True):
                out[row] = result
            return out
        W, c, E, lower, upper = (np.ascontiguousarray(a[ok]) for a in qps.stacked(len(agents)))
        lasts = [agents[j].controller.last_result if warm is None else warm[j] for j in ok]
        z0 = _warm_starts(lasts, lower.shape[1])
        solved = agents[0].solver.solve_stacked(W, c, E, lower, upper, z0)
        for row, result in zip(ok, solved, strict=True):
            out[row] = result
        return out

    def _raise_penalties(
        self, qps: StepQPs, indices: np.ndarray, solved: Sequence[Result | None]
    ) -> tuple[StepQPs, Sequence[Result | None]]:
        """Solve again, with the safety slacks' penalty raised ``PENALTY_STEP``-fold at a time
        up to ``safety.max_penalty``, the QPs of the robots ``indices`` whose plan uses a
        safety slack.

        The L1 penalty is exact only above the rows' multipliers, which grow with ``Q`` and
        the tracking error a row holds back (a slot on a 14 m lever): below them the plan
        breaks a row it could meet. A QP is raised again while its slack is in use and the
        last raise at least halved it (``SLACK_PROGRESS``); the answer of
        the largest penalty at which the solver converged is kept, with the QP it solves (so
        ``on_qp`` and the records see that QP), its iterations and solve time the sums of its
        solves. A slack still in use at ``max_penalty`` is a row the plan cannot meet, or a
        penalty still too small: logged and counted as before.
        """
        penalty, top = self._penalty_range
        if top <= penalty or (
            qps.slack_kinds is not None and all(kind == "output" for kind in qps.slack_kinds)
        ):  # (QPs of one shape without a safety slack: none to raise, no prediction made)
            return qps, solved
        todo = _safety_slack_users(qps, solved)
        if not todo:
            return qps, solved
        predictions: dict[int, Prediction] = {}  # (the QPs and results raised so far)
        results: dict[int, Result] = {}
        arrays = None if qps._arrays is None else list(qps._arrays)
        while todo and penalty < top:
            penalty = min(penalty * PENALTY_STEP, top)
            still = []
            firsts = [results.get(j, solved[j]) for j in todo]
            raised = [
                _with_safety_penalty(predictions.get(j, qps.predictions[j]), penalty) for j in todo
            ]
            answers = self._solve_raised([indices[j] for j in todo], raised, firsts)
            for j, first, prediction, result in zip(todo, firsts, raised, answers, strict=True):
                if not _usable(result, prediction):
                    continue  # keep the last converged answer; its slack is counted
                predictions[j], results[j] = (
                    prediction,
                    replace(
                        result,
                        iterations=first.iterations + result.iterations,
                        solve_time=first.solve_time + result.solve_time,
                    ),
                )
                self.max_penalty_used = max(self.max_penalty_used, penalty)
                if arrays is not None:
                    if arrays[1] is qps._arrays[1]:
                        arrays[1] = arrays[1].copy()
                    arrays[1][j] = prediction.qp.c
                if _uses_safety_slack(prediction, result) and _largest_safety_slack(
                    prediction, result
                ) < SLACK_PROGRESS * _largest_safety_slack(prediction, first):
                    still.append(j)  # the larger penalty bought something: try the next
            todo = still
        self.penalty_raises += len(results)
        if isinstance(solved, ResultBatch):
            solved = solved.replaced(results)
        else:
            solved = [results.get(j, r) for j, r in enumerate(solved)]
        if isinstance(qps.predictions, Predictions):
            raised = qps.predictions.replaced(predictions)
        else:
            raised = [predictions.get(j, p) for j, p in enumerate(qps.predictions)]
        # (a raised QP's c is a copy: the arrays are no longer the views of the block)
        stepped = replace(qps, predictions=raised, _arrays=arrays and tuple(arrays), block=None)
        return stepped, solved

    def _solve(self, qps: StepQPs, count: int) -> list[Result]:
        """The primary solver's results of the first ``count`` robots: in one call when they
        all have the same plain SDN, else robot by robot."""
        agents = self.agents[:count]
        if not (count and self._fleet.sdn) or _solve_replaced(agents):
            # (a solve replaced on an instance, as tests do, must be called)
            return [_solve(a.solver, qps.predictions[i], a) for i, a in enumerate(agents)]
        if not qps.same_shape(count):
            lasts = [a.controller.last_result for a in agents]
            shapes = (
                qps.predictions.by_shape(count)
                if isinstance(qps.predictions, Predictions)
                else None
            )
            if shapes is not None:  # (the QPs as predict_many stacked them: none made)
                return _solve_stacks(agents[0].solver, shapes, lasts, count)
            return _solve_by_shape(agents[0].solver, qps.predictions[:count], lasts)
        W, c, E, lower, upper = qps.stacked(count)
        # the warm start of ``_warm``: each robot's last multipliers
        z0 = _last_multipliers(self._held["last_result"], agents, lower.shape[1])
        if qps.block is not None:  # (W .. upper its views)
            return agents[0].solver.solve_packed(qps.block[:count], c.shape[1], E.shape[1], z0)
        return agents[0].solver.solve_stacked(W, c, E, lower, upper, z0)

    def _solve_raised(
        self, robots: list[int], raised: list[Prediction], firsts: list[Result]
    ) -> list[Result]:
        """The primary solver's answers to the raised QPs ``raised`` of the robots ``robots``
        (their control-order indices), each warm-started from its answer in ``firsts``: in one
        call per shape when every robot has the same plain SDN (the same kernel and numbers
        as a solve each), else robot by robot."""
        agents = [self.agents[i] for i in robots]
        if not self._fleet.sdn or _solve_replaced(agents):
            return [
                _solve(a.solver, p, a, first)
                for a, p, first in zip(agents, raised, firsts, strict=True)
            ]
        return _solve_by_shape(agents[0].solver, raised, firsts)

    def _refuse(
        self, agent: _Agent, state: np.ndarray, reference: np.ndarray, prediction: Prediction
    ) -> None:
        """Raise ``NonFiniteValue`` for the robot whose state, reference or QP is not finite."""
        self._guard(agent, "state", state, _STATE_NAMES)
        self._guard(agent, "reference", reference, ("x", "y", "psi"))
        qp = prediction.qp
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # sums of infinities
                QP(W=qp.W, c=qp.c, E=qp.E, l=qp.l, h=qp.h)
            problem = "not all finite"  # pragma: no cover - QP checks what step_qps checks
        except ValueError as exc:
            problem = str(exc)
        raise NonFiniteValue(
            f"{self._where(agent)}: its QP has entries that are not finite numbers "
            f"({problem}) at the state {_show(state, _STATE_NAMES)}; the run stops "
            "here. Check the robot's constants, initial state and the MPC weights.",
            agent.name,
            self.k,
        )

    def _conclude(
        self,
        index: int,
        prediction: Prediction,
        result: Result,
        context: _StepContext,
        records: list[RobotStep],
    ) -> np.ndarray:
        """Hook, failure policy, torque guard and counts of robot ``index`` (control order);
        appends its record and returns its torques (2,)."""
        agent = self.agents[index]
        if self.on_qp is not None:
            self.on_qp(agent.name, self.k, prediction.qp, result)
        policy = ""
        if _usable(result, prediction):
            tau = agent.controller.apply(prediction, result)
        else:
            tau, result, policy = self._on_failure(index, prediction, result, context, records)
        self._guard(agent, "torque", tau, ("tau_r", "tau_l"))
        if policy:
            self.policy_uses[policy] += 1
        slack: dict[str, float] = {}
        if policy in ("", "apply") or policy.startswith("fallback:"):
            self._count_slack(prediction, result)
            slack = self._count_safety_slack(prediction, result)
            self._plans_xy[index] = _planned_poses(prediction, result)[:, :2]
            self._has_plan[index] = True
        else:
            self._has_plan[index] = False  # its plan was dropped (hold): the others extrapolate it
        records.append(self._record(index, tau, result, context, policy, slack))
        return tau

    def _conclude_all(
        self,
        count: int,
        predictions: Sequence[Prediction],
        results: Sequence[Result],
        context: _StepContext,
        states: np.ndarray,
        qps: StepQPs | None = None,
    ) -> tuple[RobotSteps, np.ndarray, FleetArrays] | None:
        """``_conclude`` of the first ``count`` robots at once, when every one's answer is
        usable and its torques finite and no ``on_qp`` hook looks: the same arithmetic, done
        on the fleet's arrays (element-wise, and ``Phi @ v`` as a stacked matmul, which is
        the same to the bit). Returns the records (made from the arrays when read), the
        torques (count, 2) and the records as arrays (``StepRecord.fleet``); None (nothing
        changed) when some robot needs the policy or the guards of ``_conclude``.

        ``qps``: the step's QPs, whose stacked ``du0``, ``y0``, ``Phi`` and (when every QP has
        the same) slack kinds are read instead of the predictions (none is made); None: all
        from ``predictions``. ``results`` as a ``ResultBatch`` of the ``count`` robots: its
        arrays are read, and no ``Result`` is made.
        """
        if self.on_qp is not None or not count:
            return None
        agents = self.agents[:count]
        kinds = None if qps is None else qps.slack_kinds
        layouts = (
            predictions.layouts(count)
            if kinds is None and isinstance(predictions, Predictions) and qps is not None
            else None
        )
        if layouts is not None and qps is not None and qps.du0 is not None:
            du0 = qps.du0[:count]  # (QPs of several slack patterns: none made)
            sizes, kinds_of = layouts
        elif kinds is None or qps is None or qps.du0 is None:
            predictions = predictions[:count]
            du0 = np.array([p.du0 for p in predictions])
            sizes = [p.qp.n for p in predictions]
            kinds_of = [p.slack_kinds for p in predictions]
        else:
            du0 = qps.du0[:count]
            sizes = [du0.shape[1] + len(kinds)] * count
            kinds_of = [kinds] * count
        batch = results if isinstance(results, ResultBatch) and len(results) == count else None
        if batch is not None and batch.x.shape[1] == sizes[0] and len(set(sizes)) == 1:
            if not batch.all_converged:
                return None
            stacked: np.ndarray | None = batch.x
            answers: Sequence[np.ndarray] = batch.x
        else:
            batch, results = None, list(results[:count])
            if not all(
                r.converged and np.shape(r.x) == (n,) for r, n in zip(results, sizes, strict=True)
            ):
                return None
            answers = [r.x for r in results]
            stacked = np.array(answers) if len(set(sizes)) == 1 else None
        if not _finite(stacked if stacked is not None else np.concatenate(answers)):
            return None
        nv = du0.shape[1]
        v = stacked[:, :nv] if stacked is not None else np.array([x[:nv] for x in answers])
        increments = du0 + v
        torques = context.torques_before[:count] + increments[:, :INPUT_SIZE]
        if not _finite(torques):
            return None
        outputs = kinds_of[0].count("output")  # (first; every robot has them)
        if outputs:
            largest = np.max(
                stacked[:, nv : nv + outputs]
                if stacked is not None
                else np.array([x[nv : nv + outputs] for x in answers]),
                axis=1,
            )
            self.max_slack = max(self.max_slack, float(np.max(largest)))
            self.slack_exceeded += int(np.count_nonzero(largest > SLACK_TOLERANCE))
        slack = self._count_safety_slacks(kinds_of, answers, nv, stacked)
        if qps is not None and qps.y0 is not None and qps.Phi is not None:
            y0, Phi = qps.y0, qps.Phi
        else:
            y0 = np.array([p.y0 for p in predictions])
            Phi = np.array([p.Phi for p in predictions])
        _poses_of_plans(y0[:count], Phi[:count], v, self._plans_xy[:count])
        self._has_plan[:count] = True
        held = self._held
        if count == len(self.agents):  # every robot's values: its rows of the step's arrays
            held["plan"].hand_out(increments)
            held["u_prev"].hand_out(torques)
            if batch is not None:
                held["last_result"].hand_out(batch)
            else:
                for agent, result in zip(agents, results, strict=True):
                    agent.controller.last_result = result
        else:  # (a robot after these is refused: each its own)
            for i, agent in enumerate(agents):
                controller = agent.controller
                controller.plan, controller.u_prev = increments[i], torques[i]
                controller.last_result = results[i] if batch is None else batch[i]
        if batch is not None:
            solves = {  # (copies: the records' arrays are the reader's, the batch the results')
                "status": ["solved"] * count,
                "converged": batch.converged.copy(),
                "iterations": batch.iterations.copy(),
                "residual": batch.residual.copy(),
                "solve_time": batch.solve_time.copy(),
            }
        else:
            solves = {
                "status": [r.status for r in results],
                "converged": np.array([r.converged for r in results], dtype=bool),
                "iterations": np.array([r.iterations for r in results], dtype=np.int64),
                "residual": np.array([r.residual for r in results], dtype=float),
                "solve_time": np.array([r.solve_time for r in results], dtype=float),
            }
        measured, desired = context.measured[:count], context.desired[:count]
        arrays = FleetArrays(
            names=self._names[:count] if count < len(self._names) else self._names,
            state=states[:count].copy(),
            torque=torques.copy(),
            reference=context.references[:count, 0].copy(),
            distance=measured[:, 0],
            desired_distance=desired[:, 0],
            angle=measured[:, 1],
            desired_angle=desired[:, 1],
            policy=[""] * count,
            **solves,
            **slack,
        )
        return RobotSteps(arrays), torques, arrays

    def _count_safety_slacks(
        self,
        kinds_of: list[tuple[str, ...]],
        answers: Sequence[np.ndarray],
        nv: int,
        stacked: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """``_count_safety_slack`` of every robot: its safety slacks (its QP's slack kinds
        ``kinds_of``), counted where in use, as ``SolveRecord``'s fields -> (count,) arrays
        (0 where a QP has no such slack); the robots grouped by their QP's slack groups (a
        few patterns per step). ``stacked``: the ``answers`` as one array (count, n), when
        of one size."""
        count = len(kinds_of)
        out = {name: np.zeros(count) for name in _SLACK_FIELDS}
        groups: dict[tuple[str, ...], list[int] | slice] = {}
        if stacked is not None and len(set(kinds_of)) == 1:
            groups[kinds_of[0]] = slice(None)  # (every robot: no index list to convert)
        else:
            for i, kinds in enumerate(kinds_of):
                groups.setdefault(kinds, []).append(i)
        for kinds, members in groups.items():
            columns = [c for c, kind in enumerate(kinds) if kind != "output"]
            if not columns:
                continue
            at = nv + np.array(columns)
            if isinstance(members, slice) and stacked is not None:
                values = stacked[:, at]  # (members, groups)
            else:
                values = np.array([answers[i][at] for i in members])
            for g, c in enumerate(columns):
                kind = kinds[c]
                column = values[:, g]
                self.max_safety_slack[kind] = max(
                    self.max_safety_slack.get(kind, 0.0), float(np.max(column))
                )
                self.safety_slack_uses[kind] += int(np.count_nonzero(column > SLACK_TOLERANCE))
                out[f"{kind}_slack"][members] = column
        return out

    def _on_failure(
        self,
        index: int,
        prediction: Prediction,
        result: Result,
        context: _StepContext,
        records: list[RobotStep],
    ) -> tuple[np.ndarray, Result, str]:
        """Apply the failure policy to a QP the primary solver did not solve."""
        agent = self.agents[index]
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
        if result.status == "not_strictly_convex":
            # no policy helps a QP that double precision cannot hold: name the likely cause
            hint = (
                f" Its Hessian is not positive definite in double precision: mpc.horizon "
                f"(N = {self.horizon}, {self.horizon * self.dt:g} s) is likely too long for "
                "mpc.Q and mpc.R; shorten it or raise mpc.R."
            )
        elif not isinstance(self.on_failure, FallbackPolicy):
            hint = (
                " Let the run go on with solver.on_failure: hold or "
                f"{{fallback: {suggested_fallback(self.solver_name)}}}."
            )
        else:
            hint = ""
        limits = agent.controller.settings
        has_output_limits = np.any(np.isfinite(limits.y_min) | np.isfinite(limits.y_max))
        if has_output_limits and "infeasible" in result.status:
            hint += (
                " The constraints cannot all be met at this step: mpc.soft_output_limits "
                "{penalty: ...} keeps the QP feasible when the output limits conflict."
            )
        abort_record = self._record(index, agent.controller.u_prev.copy(), result, context, "abort")
        rest = [self._skipped(other, context) for other in range(index + 1, len(self.agents))]
        # (the robots concluded before it keep their solver reports, but none of their new
        # torques is applied: their records hold the torques of the step before)
        records = [
            replace(r, torque=context.torques_before[i].copy()) for i, r in enumerate(records)
        ]
        raise SolverFailed(
            f"{self._where(agent)}: {failed}; solver.on_failure is abort, so the run stops "
            f"and nothing of this step is applied.{hint}",
            agent.name,
            self.k,
            StepRecord(index=self.k, time=self.k * self.dt, robots=(*records, abort_record, *rest)),
        )

    def _skipped(self, index: int, context: _StepContext) -> RobotStep:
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
        u_prev = self.agents[index].controller.u_prev.copy()
        return self._record(index, u_prev, skipped, context)

    def _count_slack(self, prediction: Prediction, result: Result) -> None:
        slack = prediction.slack(result)
        if slack.size:
            largest = float(np.max(slack))
            self.max_slack = max(self.max_slack, largest)
            if largest > SLACK_TOLERANCE:
                self.slack_exceeded += 1

    def _count_safety_slack(self, prediction: Prediction, result: Result) -> dict[str, float]:
        """The safety slacks of ``result`` (group -> slack), counted where in use."""
        slack = prediction.safety_slack(result)
        for kind, value in slack.items():
            self.max_safety_slack[kind] = max(self.max_safety_slack.get(kind, 0.0), value)
            if value > SLACK_TOLERANCE:
                self.safety_slack_uses[kind] += 1
        return slack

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
        index: int,
        tau: np.ndarray,
        result: Result,
        context: _StepContext,
        policy: str = "",
        slack: dict[str, float] | None = None,
    ) -> RobotStep:
        """Robot ``index``'s record of the step: its state at the start of the step, the
        torques ``tau`` (2,), its reference now and measured formation geometry."""
        agent = self.agents[index]
        distance, angle = context.measured[index].tolist()
        desired_distance, desired_angle = context.desired[index].tolist()
        return RobotStep(
            name=agent.name,
            state=agent.state.copy(),
            torque=tau.copy(),
            reference=context.references[index, 0].copy(),
            distance=distance,
            desired_distance=desired_distance,
            angle=angle,
            desired_angle=desired_angle,
            solve=_solve_record(
                result, policy, {f"{kind}_slack": value for kind, value in (slack or {}).items()}
            ),
        )


#: SolveRecord's slack fields (``_conclude_all`` names every field of the records it makes)
_SLACK_FIELDS = ("speed_slack", "turn_slack", "robots_slack", "obstacles_slack")


def _solve_record(result: Result, policy: str, slacks: dict[str, float]) -> SolveRecord:
    """The record of ``result`` under ``policy``, with its safety slacks (field -> value)."""
    return SolveRecord(
        status=result.status,
        converged=result.converged,
        iterations=result.iterations,
        residual=result.residual,
        solve_time=result.solve_time,
        policy=policy,
        **slacks,
    )


def _solve(
    solver: Solver | None,
    prediction: Prediction,
    agent: _Agent,
    last: Result | None = None,
) -> Result:
    """The solver's result; an exception inside a backend is a failed result, not a crash.
    ``last``: the result whose multipliers warm-start it (default: the robot's last)."""
    qp = prediction.qp
    if solver is None:  # pragma: no cover - a fallback policy always has its solver
        raise RuntimeError(f"robot '{agent.name}' has no fallback solver")
    try:
        return solver.solve(qp, warm_start=_warm(agent, prediction, solver, last))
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


def _solve_by_shape(
    solver: Solver, predictions: list[Prediction], lasts: list[Result | None]
) -> list[Result]:
    """``solver.solve_stacked`` (an SDN) of QPs of several shapes: one call per shape (a
    robot's QP leaves out the safety slacks its rows do not use), each warm-started from
    ``lasts`` (the multipliers of the robot's last result, when of the same size)."""
    groups: dict[tuple[int, int], list[int]] = {}
    for j, prediction in enumerate(predictions):
        groups.setdefault((prediction.qp.n, prediction.qp.p), []).append(j)
    shapes = []
    for members in groups.values():
        qps = [predictions[j].qp for j in members]
        stacked = tuple(np.stack([getattr(q, f) for q in qps]) for f in ("W", "c", "E", "l", "h"))
        shapes.append((np.array(members), stacked))
    return _solve_stacks(solver, shapes, lasts, len(predictions))


def _solve_stacks(
    solver: Solver,
    shapes: list[tuple[np.ndarray, tuple[np.ndarray, ...]]],
    lasts: list[Result | None],
    count: int,
) -> list[Result]:
    """``_solve_by_shape`` of QPs already stacked by shape (``Predictions.by_shape``): per
    shape, the robots' indices and their ``(W, c, E, l, h)``; ``count`` robots in all."""
    out: list[Result | None] = [None] * count
    for idx, (W, c, E, lower, upper) in shapes:
        members = idx.tolist()
        z0 = _warm_starts([lasts[j] for j in members], lower.shape[1])
        for j, result in zip(members, solver.solve_stacked(W, c, E, lower, upper, z0), strict=True):
            out[j] = result
    return out  # type: ignore[return-value]


def _warm_starts(lasts: list[Result | None], rows: int) -> np.ndarray:
    """The multipliers (len(lasts), rows) that warm-start a stacked solve: each last
    result's ``z`` when it has ``rows`` entries, all finite; zeros (a cold start) otherwise."""
    z0 = np.zeros((len(lasts), rows))
    if lasts and all(last is not None and last.z.shape == (rows,) for last in lasts):
        stacked = np.array([last.z for last in lasts])  # type: ignore[union-attr]
        usable = np.isfinite(stacked).all(axis=1)
        z0[usable] = stacked[usable]
        return z0
    for row, last in enumerate(lasts):
        if last is not None and last.z.shape == (rows,) and _finite(last.z):
            z0[row] = last.z
    return z0


def _last_multipliers(held: HeldRows, agents: list[_Agent], rows: int) -> np.ndarray:
    """``_warm_starts`` of the agents' controllers' last results (len(agents), rows), read
    from the ``ResultBatch`` ``held`` (the controllers' ``last_result``) holds when every
    controller's is its row of it (the fleet's last step concluded at once), so that no
    ``Result`` is made. Read there, a row with a non-finite entry is left as it is, not
    zeroed: the SDN starts that QP cold, as from zeros (its callers' solver; tested), and
    ``solve_packed`` makes the one copy the kernel reads."""
    batch = held.array
    if (
        held.whole
        and isinstance(batch, ResultBatch)
        and len(batch) == len(agents)
        and batch.z.shape[1] == rows
    ):
        return batch.z
    return _warm_starts([agent.controller.last_result for agent in agents], rows)


def _safety_slack_users(qps: StepQPs, solved: Sequence[Result | None]) -> list[int]:
    """The QPs of ``qps`` whose answer in ``solved`` is usable and uses a safety slack
    (``_uses_safety_slack``): read from the arrays of a ``ResultBatch`` of QPs of one layout,
    else answer by answer."""
    kinds, du0 = qps.slack_kinds, qps.du0
    if isinstance(solved, ResultBatch) and kinds is not None and du0 is not None:
        nv = du0.shape[1]
        x = solved.x
        if x.shape[1] == nv + len(kinds):
            columns = _safety_columns(nv, kinds)
            usable = solved.converged & np.isfinite(x).all(axis=1)
            return np.flatnonzero(usable & (x[:, columns] > SLACK_TOLERANCE).any(axis=1)).tolist()
    patterns = qps.predictions.patterns() if isinstance(qps.predictions, Predictions) else None
    if patterns is None or du0 is None:
        return [j for j, r in enumerate(solved) if _uses_safety_slack(qps.predictions[j], r)]
    # (QPs of several slack patterns: each pattern's columns, no prediction made)
    nv = du0.shape[1]
    users = []
    for idx, own in patterns:
        columns = _safety_columns(nv, own)
        if columns:
            users += [
                j
                for j in idx.tolist()
                if j < len(solved) and _slack_in_use(solved[j], nv + len(own), columns)
            ]
    return sorted(users)


def _safety_columns(nv: int, kinds: Sequence[str]) -> list[int]:
    """The safety slacks' columns of a QP of ``nv`` increments and slacks ``kinds``."""
    return [nv + i for i, kind in enumerate(kinds) if kind != "output"]


def _uses_safety_slack(prediction: Prediction, result: Result | None) -> bool:
    """Whether ``result`` is a usable answer whose plan uses a safety slack."""
    columns = _safety_columns(prediction.du0.size, prediction.slack_kinds)
    return _slack_in_use(result, prediction.qp.n, columns)


def _slack_in_use(result: Result | None, n: int, columns: list[int]) -> bool:
    """Whether ``result`` is a usable answer of a QP of ``n`` variables (converged, of its
    size, finite) with one of its entries ``columns`` above ``SLACK_TOLERANCE``."""
    if result is None or not columns or not result.converged:
        return False
    x = np.asarray(result.x)
    return x.shape == (n,) and _finite(x) and bool(np.any(x[columns] > SLACK_TOLERANCE))


def _largest_safety_slack(prediction: Prediction, result: Result) -> float:
    """The largest safety slack of ``result`` (m/s, rad/s or m; 0 without one)."""
    return max(prediction.safety_slack(result).values(), default=0.0)


def _with_safety_penalty(prediction: Prediction, penalty: float) -> Prediction:
    """``prediction`` with its safety slacks' L1 penalty (their entries of ``c``) ``penalty``."""
    columns = _safety_columns(prediction.du0.size, prediction.slack_kinds)
    qp = prediction.qp
    c = qp.c.copy()
    c[columns] = penalty
    # (the QP its prediction holds passed QP's checks, and a finite penalty keeps c finite:
    # not checked and packed again, a third of a raise's Python)
    return replace(prediction, qp=QP.trusted(qp.W, c, qp.E, qp.l, qp.h))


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
        f"status {result.status}, residual {result.residual:.3g} after "
        f"{counted(result.iterations, 'iteration')}"
    )


def _show(values: np.ndarray, names: tuple[str, ...]) -> str:
    return "(" + ", ".join(f"{n} = {v:g}" for n, v in zip(names, values, strict=False)) + ")"


def _warm(
    agent: _Agent, prediction: Prediction, solver: Solver, last: Result | None = None
) -> Result | None:
    last = agent.controller.last_result if last is None else last
    if last is None or not solver.supports_warm_start:
        return None
    # The new QP's v is measured against the shifted plan, so the old solution maps to zero
    # change; its multipliers are the useful part of the warm start.
    if last.z.shape != (prediction.qp.p,) or not np.all(np.isfinite(last.z)):
        return None
    return _WarmStart(np.zeros(prediction.qp.n), last.z)


_SOLVER = operator.attrgetter("solver")


def _solve_replaced(agents: Sequence[_Agent]) -> bool:
    """Whether some agent's solver has its own ``solve`` (replaced on the instance, as tests
    do): then it must be called, robot by robot. The agents' solvers are ``SDNSolver``s
    (``_Fleet.sdn``): none has one while no instance ever had (a pass over 1,000 robots'
    solvers took 0.3-0.6 ms a step)."""
    if not SDNSolver.solve_replaced_anywhere:
        return False
    dicts = map(vars, map(_SOLVER, agents))  # (no Python-level pass over the robots)
    return any(map(operator.contains, dicts, itertools.repeat("solve")))


@dataclass(frozen=True)
class _WarmStart:
    x: np.ndarray
    z: np.ndarray


class _StepContext(NamedTuple):
    """What every robot's record of the step in progress reads."""

    references: np.ndarray  # (R, N + 1, 3), ClosedLoop.references()
    measured: np.ndarray  # (R, 2): formation distance (m) and angle (rad), NaN for a root
    torques_before: np.ndarray  # (R, 2): every robot's torques before this step (N m)
    desired: np.ndarray  # (R, 2): desired formation distance (m) and angle (rad), NaN for a root


@dataclass
class _Fleet:
    """What ``ClosedLoop.step`` needs that does not change between steps."""

    settings: MPCSettings  # every robot's (the scenario's mpc section)
    consts: np.ndarray  # (R, 4): RobotParams.constants() of each robot
    leaders: np.ndarray  # (R,) index of each robot's leader, -1 for a root leader
    roots: list[int]  # indices of the root leaders
    distances: np.ndarray  # (R,) m
    angles: np.ndarray  # (R,) rad
    offset: float  # rad, formation.offset_angle
    sdn: bool  # every robot's solver is an "implicit" SDN of one configuration
    no_previous: np.ndarray  # (R, 3), stands for the previous poses at step 0
    # indices of each level of the tree (roots first, then their followers, ...), each in
    # control order; None when the QPs of a step need no leader's answer nor reshaped
    # references (the paper's formation: one batch)
    levels: list[np.ndarray] | None

    def retake(self, agents: list[_Agent]) -> None:
        """The agents' new leaders, distances and angles (a formation change)."""
        index = {a.name: i for i, a in enumerate(agents)}
        self.leaders = np.array(
            [-1 if a.leader is None else index[a.leader] for a in agents], dtype=np.int64
        )
        self.distances = np.array([a.distance for a in agents], dtype=float)
        self.angles = np.array([a.angle for a in agents], dtype=float)
        if self.levels is not None:
            self.levels = _levels(self.leaders)

    @classmethod
    def make(
        cls, agents: list[_Agent], settings: MPCSettings, convention: str, staged: bool = False
    ) -> _Fleet:
        """``staged``: solve level by level (``ClosedLoop._solve_levels``)."""
        index = {a.name: i for i, a in enumerate(agents)}
        leaders = np.array(
            [-1 if a.leader is None else index[a.leader] for a in agents], dtype=np.int64
        )
        first = agents[0].solver
        sdn = all(
            type(a.solver) is SDNSolver
            and a.solver.method == "implicit"
            and a.solver.options == first.options
            for a in agents
        )
        return cls(
            settings=settings,
            consts=np.array([a.params.constants() for a in agents], dtype=float),
            leaders=leaders,
            roots=[i for i, a in enumerate(agents) if a.leader is None],
            distances=np.array([a.distance for a in agents], dtype=float),
            angles=np.array([a.angle for a in agents], dtype=float),
            offset=formation.offset_angle(convention),
            sdn=sdn,
            no_previous=np.zeros((len(agents), 3)),
            levels=_levels(leaders) if staged else None,
        )


@dataclass
class _Trail:
    """The ``trail`` followers' travelled paths of their leaders (issue 21)."""

    followers: np.ndarray  # indices of the trail followers, control order
    mask: np.ndarray  # (R,) bool: robot i is a trail follower
    along: np.ndarray  # (R,) m: the slot's offset along its leader's heading (<= 0)
    across: np.ndarray  # (R,) m: to the leader's left
    histories: dict[int, formation.PathHistory]  # leader index -> its travelled path

    #: Path kept behind a leader beyond its farthest trail slot (m): room for the approach.
    SPARE_M = 2.0

    @classmethod
    def make(
        cls, agents: list[_Agent], fleet: _Fleet, convention: str, scenario: Scenario
    ) -> _Trail | None:
        """None without a trail follower in any phase; else the paths of every robot that
        may lead one (with ``assign: optimal`` or a schedule, any robot)."""
        shape = scenario.formation
        phases = [shape.followers] + [entry.followers for entry in shape.schedule]
        trail = [f for followers in phases for f in followers if f.mode == "trail"]
        if not trail:
            return None
        behind = max(
            -formation.trail_offsets(
                np.array([f.distance]), np.deg2rad(np.array([f.angle_deg])), convention
            )[0][0]
            for f in trail
        )
        changes = shape.assign == "optimal" or len(phases) > 1
        leads = (
            range(len(agents))
            if changes
            else {int(fleet.leaders[i]) for i, a in enumerate(agents) if a.mode == "trail"}
        )
        histories = {
            lead: formation.PathHistory(agents[lead].state[:3], behind + cls.SPARE_M)
            for lead in sorted(leads)
        }
        out = cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool), None, None, histories)
        out.retake(agents, fleet, convention)
        return out

    def retake(self, agents: list[_Agent], fleet: _Fleet, convention: str) -> None:
        """The trail followers and their offsets of the agents' formation now."""
        self.mask = np.array([a.mode == "trail" for a in agents], dtype=bool)
        self.followers = np.flatnonzero(self.mask)
        self.along, self.across = formation.trail_offsets(
            np.nan_to_num(fleet.distances), np.nan_to_num(fleet.angles), convention
        )

    def references(self, follower: int, leader: int, ahead: np.ndarray) -> np.ndarray:
        """Follower ``follower``'s references (N + 1, 3) on leader ``leader``'s path, ahead of
        its history continued by ``ahead`` (N + 1, 3): its pose now and predicted poses."""
        return formation.trail_references(
            self.histories[leader].poses, ahead, self.along[follower], self.across[follower]
        )

    def restart(self, states: np.ndarray) -> None:
        """At a formation change: every path starts again, straight behind each robot's pose
        in ``states`` (R, 5); the paths the robots travelled in the formation before, to
        places the new one does not hold, are not the new formation's."""
        for lead, history in self.histories.items():
            history.restart(states[lead, :3])

    def record(self, seen: np.ndarray) -> None:
        """Add each leader's measured pose of the step (``seen`` (R, 5)) to its path."""
        for lead, history in self.histories.items():
            history.add(seen[lead, :3])


def _levels(leaders: np.ndarray) -> list[np.ndarray]:
    """Robot indices by depth in the tree (``leaders[i]``: robot i's leader, -1 for a root;
    a formation change may put a leader after its follower), each level in control order."""
    depth = np.zeros(len(leaders), dtype=int)
    for i in range(len(leaders)):
        lead = leaders[i]
        while lead >= 0:
            depth[i] += 1
            lead = leaders[lead]
    return [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)]


def _planned_poses(prediction: Prediction, result: Result | None) -> np.ndarray:
    """The poses (N, 3) a robot's MPC predicts for its plan: ``y0 + Phi v`` of its solved QP,
    or the nominal ``y0`` when the QP was not solved."""
    y = prediction.y0
    if result is not None and _usable(result, prediction):
        v = prediction.increments(result)
        return _poses_of_plans(y[None], prediction.Phi[None], v[None])[0]
    return y.reshape(-1, 3)


def _poses_of_plans(
    y0: np.ndarray, Phi: np.ndarray, v: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """``y0 + Phi v`` of R robots as poses: y0 (R, 3N), Phi (R, 3N, n), v (R, n) -> out
    (R, N, k), by default (R, N, 3); an ``out`` of k = 2 (C-contiguous) gets the positions
    alone, written in place.

    One compiled call (``rollout.plan_poses``), for one robot (``_planned_poses``) as for a
    fleet (``_conclude_all``): the same sums on every robot, so both give the same bits on
    any CPU (a matrix-vector product and a stacked one may take different BLAS kernels)."""
    if out is None:
        out = np.empty((len(y0), y0.shape[1] // 3, 3))
    plan_poses(
        np.ascontiguousarray(y0, dtype=float),
        np.ascontiguousarray(Phi, dtype=float),
        np.ascontiguousarray(v, dtype=float),
        out,
    )
    return out
