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

The solver's answer is applied whether or not it converged; its status, iterations and
residual are logged for every QP and counted in the summary, so nothing is hidden.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from solvers import QP, Result, Solver, get_solver

from . import formation
from .mpc import MPCController, Prediction
from .records import RobotStep, SolveRecord, StepRecord
from .robot import RobotParams, step
from .scenario import Scenario


@dataclass
class _Agent:
    name: str
    params: RobotParams
    controller: MPCController
    solver: Solver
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
        Called as ``on_qp(robot_name, step, qp, result)`` after each QP is solved, before its
        answer is applied (``formcli compare`` solves the same QP with other solvers there).
    """

    def __init__(
        self,
        scenario: Scenario,
        solver: str | None = None,
        solver_options: dict | None = None,
        on_qp: Callable[[str, int, QP, Result], None] | None = None,
    ) -> None:
        self.scenario = scenario
        self.solver_name = solver or scenario.solver.name
        if solver_options is None:
            same = self.solver_name == scenario.solver.name
            solver_options = dict(scenario.solver.options) if same else {}
        self.solver_options = solver_options
        self.on_qp = on_qp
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
                    solver=get_solver(self.solver_name, **self.solver_options),
                    state=state,
                    previous_pose=state[:3].copy(),
                    leader=None if follower is None else follower.leader,
                    distance=np.nan if follower is None else follower.distance,
                    angle=np.nan if follower is None else np.deg2rad(follower.angle_deg),
                )
            )
        self._by_name = {a.name: a for a in self.agents}
        self.k = 0

    def references(self, agent: _Agent) -> tuple[np.ndarray, np.ndarray]:
        """``(now, horizon)``: the pose to be at now (3,) and over steps k+1..k+N (N, 3)."""
        if agent.leader is None:
            times = (self.k + np.arange(self.horizon + 1)) * self.dt
            poses = self.scenario.leader_reference.poses(times)
            return poses[0], poses[1:]
        leader = self._by_name[agent.leader]
        now = leader.state[:3]
        if self.k == 0:
            previous = _pose_before(now, agent.state[3], agent.state[4], self.dt)
        else:
            previous = leader.previous_pose
        ahead = formation.predict_leader(now, previous, self.dt, self.horizon)
        desired_now = formation.desired_poses(now, agent.distance, agent.angle, self.convention)
        desired = formation.desired_poses(ahead, agent.distance, agent.angle, self.convention)
        return desired_now[0], desired

    def step(self) -> StepRecord:
        """Solve every robot's QP, apply the torques, advance the plants one sample."""
        records = []
        torques = []
        for agent in self.agents:
            reference_now, reference = self.references(agent)
            prediction = agent.controller.prepare(agent.state, reference)
            result = agent.solver.solve(prediction.qp, warm_start=_warm(agent, prediction))
            if self.on_qp is not None:
                self.on_qp(agent.name, self.k, prediction.qp, result)
            tau = agent.controller.apply(prediction, result)
            torques.append(tau)
            records.append(self._record(agent, tau, reference_now, result))
        record = StepRecord(index=self.k, time=self.k * self.dt, robots=tuple(records))
        for agent, tau in zip(self.agents, torques, strict=True):
            agent.previous_pose = agent.state[:3].copy()
            agent.state = step(agent.params, agent.state, tau, self.dt)
        self.k += 1
        return record

    def run(self, steps: int | None = None) -> Iterator[StepRecord]:
        """Yield a record per step for ``steps`` steps (default: the scenario's duration)."""
        total = self.scenario.simulation.steps if steps is None else steps
        for _ in range(total):
            yield self.step()

    def _record(
        self, agent: _Agent, tau: np.ndarray, reference: np.ndarray, result: Result
    ) -> RobotStep:
        if agent.leader is None:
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
            ),
        )


def _pose_before(pose: np.ndarray, speed: float, turn_rate: float, dt: float) -> np.ndarray:
    """The pose (3,) one sample before ``pose`` for a robot at ``speed`` and ``turn_rate``."""
    psi = pose[2] - dt * turn_rate
    return np.array([pose[0] - dt * speed * np.cos(psi), pose[1] - dt * speed * np.sin(psi), psi])


def _warm(agent: _Agent, prediction: Prediction) -> Result | None:
    last = agent.controller.last_result
    if last is None or not agent.solver.supports_warm_start:
        return None
    # The new QP's v is measured against the shifted plan, so the old solution maps to zero
    # change; its multipliers are the useful part of the warm start.
    if last.z.shape != (prediction.qp.p,):
        return None
    return _WarmStart(np.zeros(prediction.qp.n), last.z)


@dataclass(frozen=True)
class _WarmStart:
    x: np.ndarray
    z: np.ndarray
