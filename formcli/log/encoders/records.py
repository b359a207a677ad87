"""Encoder of the plot records: ``formcli.RobotStep`` and ``formcli.SolverStep`` per robot.

These are the topics ``/robots/<name>/state`` and ``/robots/<name>/solver`` that plots,
``inspect`` and the Python readers use; see :mod:`formcli.log.schema` for the fields.
"""

from __future__ import annotations

import math

from formcli.log import schema as log_schema
from formcli.log.encoders.primitives import floats, wrap
from formcli.log.topics import solver_topic, state_topic
from formcli.records import RobotStep


class RobotRecords:
    """One robot's two record messages, kept and updated in place every step.

    Parameters
    ----------
    name : str
        The robot.
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.state_topic = state_topic(name)
        self.solver_topic = solver_topic(name)
        self.state = log_schema.RobotStep()
        self.solver = log_schema.SolverStep()

    def encode(
        self, robot: RobotStep, index: int, time: float, out: list[tuple[str, bytes]]
    ) -> tuple[float, float, float, float, float, float, float, float, float, str]:
        """Append the state then the solver message of ``robot`` at step ``index`` to ``out``.

        Returns
        -------
        tuple
            ``(x, y, psi, ref_x, ref_y, ref_psi, tracking error, tau_r, tau_l, policy)``
            (m, rad, N·m) for the other topics.
        """
        try:
            x, y, psi, u, omega = robot.state.tolist()
            tau_r, tau_l = robot.torque.tolist()
            ref_x, ref_y, ref_psi = robot.reference.tolist()
        except AttributeError:  # not ndarrays
            x, y, psi, u, omega = floats(robot.state)
            tau_r, tau_l = floats(robot.torque)
            ref_x, ref_y, ref_psi = floats(robot.reference)
        distance = float(robot.distance)
        desired_distance = float(robot.desired_distance)
        angle = float(robot.angle)
        desired_angle = float(robot.desired_angle)
        error = math.hypot(x - ref_x, y - ref_y)
        m = self.state
        m.step = index
        m.time = float(time)
        m.x = x
        m.y = y
        m.psi = psi
        m.u = u
        m.omega = omega
        m.tau_r = tau_r
        m.tau_l = tau_l
        m.ref_x = ref_x
        m.ref_y = ref_y
        m.ref_psi = ref_psi
        m.distance = distance
        m.desired_distance = desired_distance
        m.distance_error = distance - desired_distance
        m.angle_deg = math.degrees(angle)
        m.desired_angle_deg = math.degrees(desired_angle)
        m.angle_error_deg = math.degrees(wrap(angle - desired_angle))
        m.tracking_error = error
        out.append((self.state_topic, m.SerializeToString()))
        s = robot.solve
        sm = self.solver
        sm.step = index
        sm.status = str(s.status)
        sm.converged = bool(s.converged)
        sm.iterations = int(s.iterations)
        sm.residual = float(s.residual)
        sm.solve_time_ms = float(s.solve_time) * 1e3
        policy = str(getattr(s, "policy", "") or "")
        sm.policy = policy
        sm.speed_slack_mps = float(s.speed_slack)
        sm.turn_slack_radps = float(s.turn_slack)
        sm.robots_slack_m = float(s.robots_slack)
        sm.obstacles_slack_m = float(s.obstacles_slack)
        out.append((self.solver_topic, sm.SerializeToString()))
        return x, y, psi, ref_x, ref_y, ref_psi, error, tau_r, tau_l, policy
