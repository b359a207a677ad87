"""Differential-drive robot driven by its wheel torques (paper §II.B, docs/DESIGN.md §1).

State ``s = [x, y, psi, u, omega]`` (m, m, rad, m/s, rad/s), input ``tau = [tau_r, tau_l]``
(N·m). Continuous dynamics::

    x' = u cos(psi)     u'     = (tau_r + tau_l) / (m r)
    y' = u sin(psi)     omega' = b (tau_r - tau_l) / (r I_z)
    psi' = omega

The plant is the forward-Euler step ``s(k+1) = s(k) + h s'(k)``: the paper's
``x(k+1) = f(x(k)) + g(x(k)) u(k)`` with output ``y = C s = [x, y, psi]``.

The equations are written once, as compiled functions in ``rollout`` (``rates``,
``rate_jacobian``, ``euler_step``); the functions here call them, as do the MPC prediction and
the closed loop's plant, so every path computes the same numbers on every CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formcli.model.rollout import euler_step, rate_jacobian, rates

STATE_SIZE = 5
INPUT_SIZE = 2
OUTPUT_SIZE = 3

#: Output matrix C, shape (3, 5): the pose ``[x, y, psi]``.
C = np.eye(OUTPUT_SIZE, STATE_SIZE)


@dataclass(frozen=True)
class RobotParams:
    """Physical constants of one robot.

    Parameters
    ----------
    mass : float
        m, kg.
    wheel_radius : float
        r, m.
    half_axle : float
        b, half the distance between the wheels, m.
    inertia : float
        I_z, moment of inertia about the centre of mass, kg·m².
    """

    mass: float = 2.0
    wheel_radius: float = 0.05
    half_axle: float = 0.05
    inertia: float = 1.0

    def constants(self) -> tuple[float, float, float, float]:
        """``(mass, wheel_radius, half_axle, inertia)``, the order of the compiled kernels."""
        return (
            float(self.mass),
            float(self.wheel_radius),
            float(self.half_axle),
            float(self.inertia),
        )

    def input_matrix(self) -> np.ndarray:
        """``d s'/d tau``, shape (5, 2): only the speeds respond to the torques."""
        *_, gain_speed, gain_turn = rate_jacobian(*self.constants(), 0.0, 0.0)
        B = np.zeros((STATE_SIZE, INPUT_SIZE))
        B[3, :] = gain_speed
        B[4, 0] = gain_turn
        B[4, 1] = -gain_turn
        return B


def derivative(params: RobotParams, s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Continuous-time ``s'`` (shape (5,)) at state ``s`` (5,) under torques ``tau`` (2,)."""
    _, _, psi, u, omega = (float(v) for v in s)
    return np.array(rates(*params.constants(), psi, u, omega, float(tau[0]), float(tau[1])))


def step(params: RobotParams, s: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """Forward-Euler plant step: ``s + dt * s'``, shape (5,)."""
    x, y, psi, u, omega = (float(v) for v in s)
    return np.array(
        euler_step(
            *params.constants(), float(dt), x, y, psi, u, omega, float(tau[0]), float(tau[1])
        )
    )


def step_jacobians(params: RobotParams, s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of ``step`` at ``s``: ``A = d s(k+1)/d s`` (5, 5), ``B = d s(k+1)/d tau`` (5, 2).

    The step is affine in ``tau``, so neither depends on the torque.
    """
    dxdpsi, dxdu, dydpsi, dydu, _, _ = rate_jacobian(*params.constants(), float(s[2]), float(s[3]))
    A = np.eye(STATE_SIZE)
    A[0, 2] = dt * dxdpsi
    A[0, 3] = dt * dxdu
    A[1, 2] = dt * dydpsi
    A[1, 3] = dt * dydu
    A[2, 4] = dt
    return A, dt * params.input_matrix()
