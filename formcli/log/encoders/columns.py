"""A step's records read into arrays once, for the encoders that take the fleet at once
(the fleet layout's ``/fleet`` and ``/scene``, the per-robot layout's records, the events)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from formcli.records import FleetArrays, MotionArrays, SolveArrays, StepRecord


@dataclass(frozen=True, kw_only=True)
class FleetColumns(MotionArrays, SolveArrays):
    """The robots of one step as arrays, in the step's (control) order, and where each goes
    in the run info's order (``at``): what the fleet layout's messages and events are made
    of, read once from the step's records.

    Attributes
    ----------
    at : (R,) int
        Index of each of the step's robots in the run info.
    the motion arrays of ``records.MotionArrays`` (state, torque, reference, distances, angles)
    and the solver's of ``records.SolveArrays`` (residual, solve time, slacks, converged,
    iterations, status, policy)
    """

    at: np.ndarray


_FIELDS = tuple(f.name for f in fields(FleetColumns) if f.name != "at")
"""The fields of the step's arrays (``records.FleetArrays``'s but ``names``)."""


def _fleet_of(step: StepRecord) -> FleetArrays | None:
    """The loop's arrays of ``step`` (``StepRecord.fleet``) when they are of its robots."""
    fleet = getattr(step, "fleet", None)
    if isinstance(fleet, FleetArrays) and len(fleet.names) == len(step.robots):
        return fleet
    return None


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
        fleet = _fleet_of(step)
        names = list(fleet.names) if fleet is not None else [r.name for r in step.robots]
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
        """The step's robots as arrays, read once (raises ``KeyError`` as :meth:`order`):
        the loop's own arrays of the step when it concluded the fleet at once (the same
        numbers as the records, ``StepRecord.fleet``), else read from the records."""
        at = self.order(step)
        fleet = _fleet_of(step) or FleetArrays.of(step.robots)
        return FleetColumns(at=at, **{name: getattr(fleet, name) for name in _FIELDS})

    @property
    def run_order(self) -> np.ndarray:
        """``order``'s answer for a step in the run info's order (that very array: compare it
        with ``is``)."""
        return self._run_order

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
