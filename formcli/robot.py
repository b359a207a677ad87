"""Differential-drive robot driven by its wheel torques (paper §II.B, docs/DESIGN.md §1).

State ``s = [x, y, psi, u, omega]`` (m, m, rad, m/s, rad/s), input ``tau = [tau_r, tau_l]``
(N·m). Continuous dynamics::

    x' = u cos(psi)     u'     = (tau_r + tau_l) / (m r)
    y' = u sin(psi)     omega' = b (tau_r - tau_l) / (r I_z)
    psi' = omega

The plant is the forward-Euler step ``s(k+1) = s(k) + h s'(k)``: the paper's
``x(k+1) = f(x(k)) + g(x(k)) u(k)`` with output ``y = C s = [x, y, psi]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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

    def input_matrix(self) -> np.ndarray:
        """``d s'/d tau``, shape (5, 2): only the speeds respond to the torques."""
        m, r, b, iz = self.mass, self.wheel_radius, self.half_axle, self.inertia
        B = np.zeros((STATE_SIZE, INPUT_SIZE))
        B[3, :] = 1.0 / (m * r)
        B[4, 0] = b / (r * iz)
        B[4, 1] = -b / (r * iz)
        return B


def derivative(params: RobotParams, s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Continuous-time ``s'`` (shape (5,)) at state ``s`` (5,) under torques ``tau`` (2,)."""
    _, _, psi, u, omega = s
    ds = np.empty(STATE_SIZE)
    ds[0] = u * np.cos(psi)
    ds[1] = u * np.sin(psi)
    ds[2] = omega
    ds[3:] = params.input_matrix()[3:] @ tau
    return ds


def step(params: RobotParams, s: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """Forward-Euler plant step: ``s + dt * s'``, shape (5,)."""
    x, y, psi, u, omega = (float(v) for v in s)
    tau_r, tau_l = float(tau[0]), float(tau[1])
    m, r, b, iz = params.mass, params.wheel_radius, params.half_axle, params.inertia
    # the same arithmetic as derivative(), on floats: it runs for every robot at every step
    return np.array(
        [
            x + dt * (u * math.cos(psi)),
            y + dt * (u * math.sin(psi)),
            psi + dt * omega,
            u + dt * ((tau_r + tau_l) / (m * r)),
            omega + dt * (b * (tau_r - tau_l) / (r * iz)),
        ]
    )


def step_jacobians(params: RobotParams, s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of ``step`` at ``s``: ``A = d s(k+1)/d s`` (5, 5), ``B = d s(k+1)/d tau`` (5, 2).

    The step is affine in ``tau``, so neither depends on the torque.
    """
    _, _, psi, u, _ = s
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    A = np.eye(STATE_SIZE)
    A[0, 2] = -dt * u * sin_psi
    A[0, 3] = dt * cos_psi
    A[1, 2] = dt * u * cos_psi
    A[1, 3] = dt * sin_psi
    A[2, 4] = dt
    return A, dt * params.input_matrix()
