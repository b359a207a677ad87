"""Encoder of the plot records: ``formcli.RobotStep`` and ``formcli.SolverStep`` per robot.

These are the topics ``/robots/<name>/state`` and ``/robots/<name>/solver`` that plots,
``inspect`` and the Python readers use; see :mod:`formcli.log.schema` for the fields.

:class:`StepRecords` writes every robot's two messages of a step at once from the step's
arrays (:mod:`.columns`); :class:`RobotRecords` writes one robot's with protobuf's own
message classes: the definition the fast path is held to (``tests/log/test_encoders.py``
compares their bytes), and the topics of a robot.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from google.protobuf.descriptor_pb2 import FieldDescriptorProto

from formcli.log import schema as log_schema
from formcli.log.encoders.primitives import field_key, floats, string_field, varint, wrap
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


_RAD_TO_DEG = 180.0 / math.pi  # (math.degrees multiplies by this very number)

_STATE_DOUBLES = [
    (f.name, f.number)
    for f in log_schema.RobotStep.DESCRIPTOR.fields
    if f.type == FieldDescriptorProto.TYPE_DOUBLE
]
"""(name, field number) of ``formcli.RobotStep``'s doubles, in field order (``time`` first)."""


def _varint_field(number: int, value: int) -> bytes:
    """A varint field as protobuf writes it: nothing for 0 (proto3)."""
    return b"" if not value else field_key(number, 0) + varint(value)


def angle_error_deg(
    angle: np.ndarray, desired: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """``wrap(angle - desired)`` in degrees (``angle``, ``desired`` in rad): the angle error
    of ``formcli.RobotStep``, written into ``out`` when given."""
    error = np.subtract(angle, desired, out=out)
    np.subtract(np.pi, error, out=error)
    np.mod(error, 2 * np.pi, out=error)
    np.subtract(np.pi, error, out=error)
    return np.multiply(error, _RAD_TO_DEG, out=error)


def robot_step_fields(c: Any, tracking_error: np.ndarray) -> dict[str, np.ndarray]:
    """The number fields of ``formcli.RobotStep`` but ``step`` and ``time`` for the robots of
    a step's columns (``encoders.columns.FleetColumns``, or any object with their arrays in
    one order), given their tracking errors (m): ``math.degrees``'s and ``wrap``'s arithmetic
    on arrays, the same numbers to the bit."""
    state, torque, reference = c.state, c.torque, c.reference
    with np.errstate(invalid="ignore"):  # (NaN and inf are logged as they are)
        return {
            "x": state[:, 0],
            "y": state[:, 1],
            "psi": state[:, 2],
            "u": state[:, 3],
            "omega": state[:, 4],
            "tau_r": torque[:, 0],
            "tau_l": torque[:, 1],
            "ref_x": reference[:, 0],
            "ref_y": reference[:, 1],
            "ref_psi": reference[:, 2],
            "distance": c.distance,
            "desired_distance": c.desired_distance,
            "distance_error": c.distance - c.desired_distance,
            "angle_deg": c.angle * _RAD_TO_DEG,
            "desired_angle_deg": c.desired_angle * _RAD_TO_DEG,
            "angle_error_deg": angle_error_deg(c.angle, c.desired_angle),
            "tracking_error": tracking_error,
        }


class DoubleRows:
    """Rows of proto3 double fields packed by numpy at once, as protobuf writes them (a field
    whose value is +0.0 is left out; -0.0 and NaN are written), for many messages of one
    type: each row's bytes are a slice of one buffer.

    Parameters
    ----------
    numbers : list of int
        The fields' numbers, in the order protobuf writes them (field order).
    """

    def __init__(self, numbers: list[int]) -> None:
        keys = [field_key(n, 1) for n in numbers]
        self._width = sum(len(k) + 8 for k in keys)
        self._template = np.frombuffer(b"".join(k + bytes(8) for k in keys), np.uint8)
        # which field each byte belongs to, and where each field's 8 bytes start
        self._field_of_byte = np.repeat(np.arange(len(keys)), [len(k) + 8 for k in keys])
        starts = np.cumsum([0] + [len(k) + 8 for k in keys])[:-1]
        self._value_at = np.array([s + len(k) for s, k in zip(starts, keys, strict=True)])

    def pack(self, values: np.ndarray) -> tuple[bytes, np.ndarray]:
        """``values`` (R, fields) as one buffer of R rows, and the rows' ends (R,) in it."""
        values = np.ascontiguousarray(values, dtype="<f8")
        rows = len(values)
        out = np.empty((rows, self._width), np.uint8)
        out[:] = self._template
        raw = values.view(np.uint8).reshape(rows, -1, 8)
        for field, at in enumerate(self._value_at.tolist()):
            out[:, at : at + 8] = raw[:, field]
        written = values.view(np.uint64) != 0  # (+0.0 alone has all bits zero)
        keep = written[:, self._field_of_byte]
        ends = np.cumsum(keep.sum(axis=1))
        return out[keep].tobytes(), ends


class StepRecords:
    """Every robot's ``formcli.RobotStep`` and ``formcli.SolverStep`` of one step at once,
    byte for byte what :class:`RobotRecords` writes for each robot (``tests/log``
    compares them), from the step's arrays (``encoders.fleet.FleetColumns``): the doubles
    of all robots are packed by :class:`DoubleRows`, the few distinct heads (status,
    converged, iterations) and policies encoded once each."""

    def __init__(self) -> None:
        self._state = DoubleRows([n for _, n in _STATE_DOUBLES])
        solver = {f.name: f.number for f in log_schema.SolverStep.DESCRIPTOR.fields}
        self._solver = solver
        self._timing = DoubleRows([solver["residual"], solver["solve_time_ms"]])
        self._slacks = DoubleRows(
            [solver[n] for n in ("speed_slack_mps", "turn_slack_radps")]
            + [solver[n] for n in ("robots_slack_m", "obstacles_slack_m")]
        )
        self._heads: dict[tuple, bytes] = {}
        self._policies: dict[str, bytes] = {}

    def encode(self, index: int, time: float, c: Any) -> tuple[list[bytes], list[bytes], dict]:
        """The state and the solver messages of the step's robots (in its order), and the
        derived numbers the other topics take (``error``: each robot's tracking error, m)."""
        with np.errstate(invalid="ignore"):  # (NaN and inf are logged as they are)
            state, reference = c.state, c.reference
            dx = (state[:, 0] - reference[:, 0]).tolist()
            dy = (state[:, 1] - reference[:, 1]).tolist()
            error = [math.hypot(a, b) for a, b in zip(dx, dy, strict=True)]  # (math's, not libm's)
            doubles = robot_step_fields(c, np.array(error, dtype=float))
            doubles["time"] = np.full(len(state), float(time))
        values = np.column_stack([doubles[name] for name, _ in _STATE_DOUBLES])
        step_field = _varint_field(1, int(index))
        states = _rows_of(step_field, *self._state.pack(values))
        timing = _slices(*self._timing.pack(np.column_stack([c.residual, c.solve_time * 1e3])))
        slacks = _slices(
            *self._slacks.pack(
                np.column_stack([c.speed_slack, c.turn_slack, c.robots_slack, c.obstacles_slack])
            )
        )
        heads, policies = self._heads, self._policies
        number = self._solver
        solvers = []
        for status, converged, iterations, policy, t, s in zip(
            c.status,
            c.converged.tolist(),
            c.iterations.tolist(),
            c.policy,
            timing,
            slacks,
            strict=True,
        ):
            key = (status, converged, iterations)
            head = heads.get(key)
            if head is None:
                head = heads[key] = (
                    string_field(number["status"], status)
                    + (field_key(number["converged"], 0) + b"\x01" if converged else b"")
                    + _varint_field(number["iterations"], iterations)
                )
            tail = policies.get(policy)
            if tail is None:
                tail = policies[policy] = string_field(number["policy"], policy)
            solvers.append(step_field + head + t + tail + s)
        return states, solvers, {"error": error}


def _slices(buffer: bytes, ends: np.ndarray) -> list[bytes]:
    """The rows of a :meth:`DoubleRows.pack` buffer."""
    view = memoryview(buffer)
    stops = ends.tolist()
    return [bytes(view[a:b]) for a, b in zip([0, *stops[:-1]], stops, strict=True)]


def _rows_of(prefix: bytes, buffer: bytes, ends: np.ndarray) -> list[bytes]:
    stops = ends.tolist()
    return [prefix + buffer[a:b] for a, b in zip([0, *stops[:-1]], stops, strict=True)]
