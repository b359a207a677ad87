"""Per-robot values held as the rows of one fleet array, so that a step of R robots hands them
out, and reads them back, without a pass over the robots in Python.

Each robot's objects keep their own values (an agent's ``state``, a controller's ``plan``,
``u_prev`` and last result): the robot-by-robot code, the tests and the API read and set them
one by one. The closed loop computes them for the whole fleet as (R, ...) arrays, though, and
giving R objects a row each, then stacking R rows again at the next step, was a Python loop
over the robots at every step (about 1 us a robot at 100 robots). Here a value is a
:class:`HeldRow` (a descriptor): an object bound to row ``i`` of a :class:`HeldRows` reads
``rows.array[i]`` (a view, made when read: an in-place change of it is a change of the fleet's
array); setting the value unbinds the object, which holds its own value from then on, and
marks its row detached. The loop replaces ``rows.array`` once a step (:meth:`HeldRows.hand_out`,
which binds again only the objects detached since the last) and reads the fleet's values back
as one copy of it while no object is detached (:meth:`HeldRows.stacked`); else it stacks the
objects' values one by one, as before.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class HeldRow:
    """An attribute whose value is either the object's own or row ``i`` of a :class:`HeldRows`
    it is bound to. The class attribute itself is not readable (so that a dataclass field of
    this kind has no default)."""

    __slots__ = ("_own", "_at")

    def __set_name__(self, owner: type, name: str) -> None:
        self._own = f"_{name}_own"
        self._at = f"_{name}_at"

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            raise AttributeError(self._own[1:-4])
        values = obj.__dict__
        at = values.get(self._at)
        if at is not None:
            rows, i = at
            return rows.array[i]
        try:
            return values[self._own]
        except KeyError:  # (never set: as a plain attribute, so that hasattr says False)
            raise AttributeError(self._own[1:-4]) from None

    def __set__(self, obj: Any, value: Any) -> None:
        values = obj.__dict__
        at = values.pop(self._at, None)
        if at is not None:
            at[0].detached.add(at[1])
        values[self._own] = value

    def bind(self, obj: Any, rows: HeldRows, i: int) -> None:
        """Make row ``i`` of ``rows`` the value of ``obj``'s attribute."""
        values = obj.__dict__
        values.pop(self._own, None)
        values[self._at] = (rows, i)


class HeldRows:
    """The values of attribute ``field`` of ``holders`` (R objects) as the rows of one array.

    Parameters
    ----------
    holders : sequence of objects
        Their classes define ``field`` as a :class:`HeldRow`.
    field : str
        The attribute's name.

    Attributes
    ----------
    array : ndarray or sequence, shape (R, ...), or None
        Row i the value of holder i while it is bound; None before the first ``hand_out``.
    detached : set of int
        The holders given a value of their own since the last ``hand_out``.
    """

    __slots__ = ("array", "detached", "_holders", "_field")

    def __init__(self, holders: Sequence[Any], field: str) -> None:
        self._holders = list(holders)
        self._field = field
        self.array: Any = None
        self.detached: set[int] = set(range(len(self._holders)))

    def hand_out(self, array: Any) -> None:
        """Make row i of ``array`` (R rows: an ndarray, or a sequence such as a
        ``ResultBatch``) the value of holder i, for every holder (one whose class does not
        define the attribute as a ``HeldRow`` stays detached)."""
        self.array = array
        if self.detached:
            holders, field = self._holders, self._field
            for i in list(self.detached):
                row = _descriptor(type(holders[i]), field)
                if row is not None:
                    row.bind(holders[i], self, i)
                    self.detached.discard(i)

    @property
    def whole(self) -> bool:
        """Whether every holder's value is its row of ``array``."""
        return self.array is not None and not self.detached

    def stacked(self) -> np.ndarray:
        """Every holder's value stacked, (R, ...) float64: a copy of ``array`` while every
        holder is bound, else the holders' values one by one."""
        if self.whole and isinstance(self.array, np.ndarray) and self.array.dtype == np.float64:
            return self.array.copy()
        return np.array([getattr(h, self._field) for h in self._holders], dtype=float)


def _descriptor(cls: type, field: str) -> HeldRow | None:
    """The ``HeldRow`` that defines ``field`` on ``cls`` (or a base), or None."""
    for base in cls.__mro__:
        if field in base.__dict__:
            found = base.__dict__[field]
            return found if isinstance(found, HeldRow) else None
    return None
