"""A step's records read into arrays once, for the encoders that take the fleet at once
(the fleet layout's ``/fleet`` and ``/scene``, the per-robot layout's records, the events)."""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

from formcli.records import MotionArrays, StepRecord


@dataclass(frozen=True, kw_only=True)
class FleetColumns(MotionArrays):
    """The robots of one step as arrays, in the step's (control) order, and where each goes
    in the run info's order (``at``): what the fleet layout's messages and events are made
    of, read once from the step's records.

    Attributes
    ----------
    at : (R,) int
        Index of each of the step's robots in the run info.
    the motion arrays of ``records.MotionArrays`` (state, torque, reference, distances, angles)
    residual, solve_time, speed_slack, turn_slack, robots_slack, obstacles_slack : (R,)
    converged : (R,) bool; iterations : (R,) int
    status, policy : list of str
    """

    at: np.ndarray
    residual: np.ndarray
    solve_time: np.ndarray
    speed_slack: np.ndarray
    turn_slack: np.ndarray
    robots_slack: np.ndarray
    obstacles_slack: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    status: list[str]
    policy: list[str]


_STATE = operator.attrgetter("state")
_TORQUE = operator.attrgetter("torque")
_REFERENCE = operator.attrgetter("reference")
_SOLVE = operator.attrgetter("solve")


def _rows(values: list, width: int) -> np.ndarray:
    """Vectors of ``width`` numbers (arrays or sequences) as one (len, width) array."""
    if not values:
        return np.zeros((0, width))
    return np.concatenate(values).astype(float, copy=False).reshape(-1, width)


def _numbers(values: list, dtype: type = float) -> np.ndarray:
    return np.fromiter(values, dtype, len(values))


_ARRAY_SHAPES = (
    ("state", 5),
    ("torque", 2),
    ("reference", 3),
    ("distance", 0),
    ("desired_distance", 0),
    ("angle", 0),
    ("desired_angle", 0),
)
"""The fields of the loop's step arrays (``StepRecord.fleet``) and their widths (0: (R,))."""


def _given_arrays(fleet: Any, count: int) -> tuple[np.ndarray, ...] | None:
    """The step arrays the loop gave (``StepRecord.fleet``), as float arrays of the expected
    shapes for ``count`` robots; None when it gave none (or others)."""
    if fleet is None:
        return None
    out = []
    for name, width in _ARRAY_SHAPES:
        values = np.asarray(getattr(fleet, name, None), dtype=float)
        if values.shape != ((count, width) if width else (count,)):
            return None
        out.append(values)
    return tuple(out)


class StepColumns:
    """Reads the steps of one run into :class:`FleetColumns`.

    Parameters
    ----------
    names : list of str
        The run info's robots, in its order.
    """

    def __init__(self, names: list[str]) -> None:
        self.names = list(names)
        self._index = {name: i for i, name in enumerate(self.names)}
        self._order: tuple[list[str], np.ndarray] | None = None  # the last step's names, at
        self._run_order = np.arange(len(self.names))

    def order(self, step: StepRecord) -> np.ndarray:
        """Where each robot of ``step`` goes in the arrays (its index in the run info).

        Raises
        ------
        KeyError
            A robot of the step is not in the run info.
        """
        names = [r.name for r in step.robots]
        if self._order is not None and self._order[0] == names:
            return self._order[1]  # (the control order changes only with the formation)
        index = self._index
        try:
            at = np.fromiter((index[n] for n in names), np.int64, len(names))
        except KeyError as exc:
            raise KeyError(f"robot {exc.args[0]!r} is not in the run info") from None
        if np.array_equal(at, self._run_order):
            at = self._run_order  # (so that in_run_order knows it by identity)
        self._order = (names, at)
        return at

    def columns(self, step: StepRecord) -> FleetColumns:
        """The step's robots as arrays, read once (raises ``KeyError`` as :meth:`order`)."""
        robots = step.robots
        at = self.order(step)
        solves = list(map(_SOLVE, robots))
        # the loop's own arrays of the step, when it concluded the fleet at once (the same
        # numbers as the records: ``StepRecord.fleet``); else read from the records
        given = _given_arrays(getattr(step, "fleet", None), len(robots))
        if given is None:
            given = (
                _rows(list(map(_STATE, robots)), 5),
                _rows(list(map(_TORQUE, robots)), 2),
                _rows(list(map(_REFERENCE, robots)), 3),
                _numbers([r.distance for r in robots]),
                _numbers([r.desired_distance for r in robots]),
                _numbers([r.angle for r in robots]),
                _numbers([r.desired_angle for r in robots]),
            )
        return FleetColumns(
            at=at,
            **{name: values for (name, _), values in zip(_ARRAY_SHAPES, given, strict=True)},
            residual=_numbers([s.residual for s in solves]),
            solve_time=_numbers([s.solve_time for s in solves]),
            speed_slack=_numbers([s.speed_slack for s in solves]),
            turn_slack=_numbers([s.turn_slack for s in solves]),
            robots_slack=_numbers([s.robots_slack for s in solves]),
            obstacles_slack=_numbers([s.obstacles_slack for s in solves]),
            converged=_numbers([s.converged for s in solves], bool),
            iterations=_numbers([s.iterations for s in solves], np.int64),
            status=[str(s.status) for s in solves],
            policy=[str(s.policy or "") for s in solves],
        )

    def in_run_order(
        self, values: np.ndarray, at: np.ndarray, fill: float = math.nan
    ) -> np.ndarray:
        """``values`` of the step's robots (first axis) in the run info's order, ``fill``
        for robots the step lacks; ``values`` itself when the orders agree (the step's
        control order often is the run info's)."""
        if at is self._run_order:
            return values
        out = np.full((len(self.names), *values.shape[1:]), fill, dtype=values.dtype)
        out[at] = values
        return out

    def texts_in_run_order(self, values: list[str], at: np.ndarray) -> list[str]:
        if at is self._run_order:
            return values
        out = [""] * len(self.names)
        for i, text in zip(at.tolist(), values, strict=True):
            out[i] = text
        return out
