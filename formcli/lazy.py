"""A sequence whose items are made when first read.

A fleet's step holds its results, predictions and records as arrays; the loop's own readers
read the arrays, and a user who reads one robot's item gets an object made then and kept.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any, TypeVar

T = TypeVar("T")


class MadeWhenRead(Sequence[T]):
    """A sequence of ``length`` items, item ``i`` made by :meth:`_make` when first read and
    kept (read again, the same object). A slice is a list of the items (``_slice``: the type
    it is made as). Subclasses define ``_make``.
    """

    __slots__ = ("_items",)
    _slice: type = list

    def __init__(self, length: int) -> None:
        self._items: list[T | None] = [None] * length

    def _make(self, index: int) -> T:
        """The item at ``index`` (0 <= index < len(self))."""
        raise NotImplementedError

    def _set(self, items: dict[int, T]) -> None:
        """Keep ``items`` (index -> item) as the items at those indices."""
        for index, item in items.items():
            self._items[index] = item

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return self._slice(self[i] for i in range(*index.indices(len(self))))
        item = self._items[index]
        if item is None:
            item = self._items[index] = self._make(index % len(self._items))
        return item

    def __iter__(self) -> Iterator[T]:
        return (self[i] for i in range(len(self)))
