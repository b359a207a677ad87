"""Perturbations of a closed-loop run: measurement noise, torque disturbances, model mismatch.

All are off by default (the scenario's ``noise``, ``disturbance`` and each robot's ``plant``
blocks) and then :func:`perturbations` returns None: the loop runs exactly as without them.
When on, each is deterministic from its seed, and :meth:`Perturbations.summary` goes into
the log's ``formcli.result`` metadata (the scenario, attached to the log, holds the settings).

- **Measurement noise** (``noise: {position_m, heading_deg, seed}``): at every step each
  robot measures its own pose and its followers measure its pose, each the true pose plus
  Gaussian noise of standard deviation ``position_m`` on x and on y and ``heading_deg`` on
  the heading. A robot's own measurement feeds its MPC (its speed and turn rate are measured
  without noise); the measurement of a leader's pose is one per leader and step, shared by
  its followers, and it is what their references are built from (finite differences of
  the last two included). The records, the log and the verdict keep the true states.
- **Torque disturbances** (``disturbance: {torque_nm, bias_nm, seed}``): the plant applies
  each wheel's torque plus ``bias_nm`` plus Gaussian noise of standard deviation
  ``torque_nm``; the controller and the log see the torque it asked for.
- **Model mismatch** (``robots[i].plant: {mass, inertia, wheel_radius, half_axle}``): the
  plant steps with these constants, the controller predicts with the robot's nominal ones.

Draws come from two generators (noise, disturbance), each seeded by its own seed, in step
order, so that one perturbation does not change the other's draws.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from formcli.scenario.models import Robot, Scenario

_POSE = 3  # x, y, psi


class Perturbations:
    """The perturbations of one run, for robots in the loop's order.

    Parameters
    ----------
    scenario : Scenario
    robots : sequence of Robot
        The scenario's robots in the order of the loop's arrays (control order).
    """

    def __init__(self, scenario: Scenario, robots: Sequence[Robot]) -> None:
        self.names = [r.name for r in robots]
        noise, disturbance = scenario.noise, scenario.disturbance
        self.noise = noise
        self.disturbance = disturbance
        self._pose_std = np.array(
            [noise.position_m, noise.position_m, np.deg2rad(noise.heading_deg)], dtype=float
        )
        self._noisy = bool(np.any(self._pose_std > 0))
        # a generator only for what draws (numpy.random: 5 ms of every run's start-up)
        self._noise_rng = np.random.default_rng(noise.seed) if self._noisy else None
        self._torque_std = float(disturbance.torque_nm)
        self._bias = np.array(disturbance.bias_nm, dtype=float)
        self._disturbed = self._torque_std > 0 or bool(np.any(self._bias != 0))
        self._torque_rng = np.random.default_rng(disturbance.seed) if self._disturbed else None
        plants = [r.plant_params() for r in robots]
        #: (R, 4): mass, wheel radius, half axle, inertia of the simulated robots
        self.plant_consts = np.array([p.constants() for p in plants], dtype=float)
        self.mismatch = {
            r.name: r.plant.model_dump(exclude_none=True)
            for r in robots
            if r.plant.model_dump(exclude_none=True)
        }
        self.steps = 0
        self.max_position_noise_m = 0.0
        self.max_heading_noise_deg = 0.0
        self.max_torque_disturbance_nm = 0.0

    @property
    def active(self) -> bool:
        return self._noisy or self._disturbed or bool(self.mismatch)

    def measure(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """This step's measurements of the true ``states`` (R, 5).

        Returns
        -------
        own : ndarray, shape (R, 5)
            What each robot measures of itself (pose noisy, speed and turn rate true).
        seen : ndarray, shape (R, 5)
            Each robot's state as its followers measure it (pose noisy, independently).
        """
        if self._noise_rng is None:  # (not noisy)
            return states, states
        draws = self._noise_rng.standard_normal((2, states.shape[0], _POSE)) * self._pose_std
        own, seen = states.copy(), states.copy()
        own[:, :_POSE] += draws[0]
        seen[:, :_POSE] += draws[1]
        self.steps += 1
        position = np.abs(draws[:, :, :2])
        self.max_position_noise_m = max(self.max_position_noise_m, float(position.max()))
        heading = float(np.rad2deg(np.abs(draws[:, :, 2]).max()))
        self.max_heading_noise_deg = max(self.max_heading_noise_deg, heading)
        return own, seen

    def applied(self, torques: np.ndarray) -> np.ndarray:
        """The torques (R, 2) the plants apply for the controllers' ``torques`` (R, 2)."""
        if self._torque_rng is None:  # (not disturbed)
            return torques
        extra = self._bias + self._torque_rng.standard_normal(torques.shape) * self._torque_std
        self.max_torque_disturbance_nm = max(
            self.max_torque_disturbance_nm, float(np.abs(extra).max())
        )
        return torques + extra

    def summary(self) -> dict:
        """The settings and the largest perturbations drawn so far (JSON-able)."""
        out: dict = {}
        if self._noisy:
            out["noise"] = {
                **self.noise.model_dump(),
                "max_position_noise_m": self.max_position_noise_m,
                "max_heading_noise_deg": self.max_heading_noise_deg,
            }
        if self._disturbed:
            out["disturbance"] = {
                **self.disturbance.model_dump(mode="json"),
                "max_torque_disturbance_nm": self.max_torque_disturbance_nm,
            }
        if self.mismatch:
            out["plant"] = self.mismatch
        return out


def perturbations(scenario: Scenario, robots: Sequence[Robot]) -> Perturbations | None:
    """The run's perturbations, or None when the scenario has none."""
    found = Perturbations(scenario, robots)
    return found if found.active else None
