"""Compiled nominal rollout and output sensitivities of the MPC prediction (numba).

The MPC builds, at every step and for every robot, the nominal trajectory of the forward-Euler
plant and the sensitivity ``Phi`` of its predicted poses to the increments (``mpc.predict``).
Written with numpy per sample this was 90 % of a closed-loop step; this kernel does the same
arithmetic (``robot.step`` and ``robot.step_jacobians`` with the structure of ``A`` written
out) in one compiled loop. ``tests/test_mpc.py`` holds it to finite differences of the
nonlinear model.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; pure Python is correct too

    def njit(*args, **kwargs):
        return (lambda fn: fn) if not args or not callable(args[0]) else args[0]


@njit(cache=True)
def rollout(
    mass: float,
    wheel_radius: float,
    half_axle: float,
    inertia: float,
    dt: float,
    state: np.ndarray,
    nominal_inputs: np.ndarray,
    horizon: int,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """Nominal poses and their sensitivities over the horizon.

    Parameters
    ----------
    mass, wheel_radius, half_axle, inertia : float
        Robot constants (kg, m, m, kg·m²).
    dt : float
        Sample time (s).
    state : ndarray, shape (5,)
        State at step k.
    nominal_inputs : ndarray, shape (Nu, 2)
        Nominal torques of input steps 0..Nu-1 (held after).
    horizon : int
        N.

    Returns
    -------
    Phi : ndarray, shape (3N, 2Nu)
        d y(k+j) / d v for the increments v (block (j, i)).
    y0 : ndarray, shape (3N,)
        Nominal poses at k+1..k+N.
    """
    control_horizon = nominal_inputs.shape[0]
    m = 2 * control_horizon
    b_speed = dt / (mass * wheel_radius)
    b_turn = dt * half_axle / (wheel_radius * inertia)
    sens = np.zeros((5, m))
    Phi = np.empty((3 * horizon, m))
    y0 = np.empty(3 * horizon)
    x, y, psi, u, omega = state[0], state[1], state[2], state[3], state[4]
    for t in range(horizon):
        cos_psi, sin_psi = np.cos(psi), np.sin(psi)
        applied = min(t, control_horizon - 1)
        for col in range(m):
            s0, s1, s2, s3, s4 = (
                sens[0, col],
                sens[1, col],
                sens[2, col],
                sens[3, col],
                sens[4, col],
            )
            sens[0, col] = s0 + dt * (-u * sin_psi * s2 + cos_psi * s3)
            sens[1, col] = s1 + dt * (u * cos_psi * s2 + sin_psi * s3)
            sens[2, col] = s2 + dt * s4
        for block in range(applied + 1):
            sens[3, 2 * block] += b_speed
            sens[3, 2 * block + 1] += b_speed
            sens[4, 2 * block] += b_turn
            sens[4, 2 * block + 1] -= b_turn
        tau_r = nominal_inputs[applied, 0]
        tau_l = nominal_inputs[applied, 1]
        x, y, psi, u, omega = (
            x + dt * u * cos_psi,
            y + dt * u * sin_psi,
            psi + dt * omega,
            u + b_speed * (tau_r + tau_l),
            omega + b_turn * (tau_r - tau_l),
        )
        for row in range(3):
            for col in range(m):
                Phi[3 * t + row, col] = sens[row, col]
        y0[3 * t] = x
        y0[3 * t + 1] = y
        y0[3 * t + 2] = psi
    return Phi, y0
