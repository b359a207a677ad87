"""formcli.lazy: items made once, when first read; indices and slices as a sequence's."""

from __future__ import annotations

import pytest

from formcli.lazy import MadeWhenRead


class Squares(MadeWhenRead[list]):
    __slots__ = ("made",)

    def __init__(self, length: int) -> None:
        super().__init__(length)
        self.made: list[int] = []

    def _make(self, index: int) -> list:
        self.made.append(index)
        return [index * index]


def test_an_item_is_made_when_first_read_and_kept() -> None:
    seq = Squares(4)
    assert seq.made == [] and len(seq) == 4
    first = seq[2]
    assert first == [4] and seq.made == [2]
    assert seq[2] is first and seq[-2] is first and seq.made == [2]


def test_negative_indices_slices_and_iteration_read_the_same_items() -> None:
    seq = Squares(5)
    assert seq[-1] == [16] and seq.made == [4]
    assert seq[1:4] == [[1], [4], [9]] and isinstance(seq[1:4], list)
    assert list(seq) == [[0], [1], [4], [9], [16]]
    assert sorted(seq.made) == [0, 1, 2, 3, 4]  # each once
    assert seq.index([9]) == 3 and [4] in seq


def test_out_of_range_raises_index_error() -> None:
    seq = Squares(2)
    with pytest.raises(IndexError):
        seq[2]
    with pytest.raises(IndexError):
        seq[-3]
    assert seq.made == []


def test_set_items_are_read_as_given_and_never_made() -> None:
    seq = Squares(3)
    given = ["given"]
    seq._set({1: given})
    assert seq[1] is given and seq.made == []


def test_a_subclass_must_say_how_an_item_is_made() -> None:
    with pytest.raises(NotImplementedError):
        MadeWhenRead(1)[0]
