"""Values held as the rows of one array (``formcli.model.held_rows``)."""

from __future__ import annotations

import numpy as np
import pytest

from formcli.model.held_rows import HeldRow, HeldRows


class _Holder:
    value = HeldRow()

    def __init__(self, value: np.ndarray) -> None:
        self.value = value


class _Other:  # a holder whose attribute is a plain one
    def __init__(self, value: np.ndarray) -> None:
        self.value = value


def test_holders_read_their_rows_and_the_stack_is_a_copy_of_the_array():
    holders = [_Holder(np.full(3, float(i))) for i in range(4)]
    rows = HeldRows(holders, "value")
    assert not rows.whole
    np.testing.assert_array_equal(rows.stacked(), np.repeat(np.arange(4.0), 3).reshape(4, 3))
    array = np.arange(12.0).reshape(4, 3)
    rows.hand_out(array)
    assert rows.whole
    for i, holder in enumerate(holders):
        np.testing.assert_array_equal(holder.value, array[i])
        assert np.shares_memory(holder.value, array)
    stacked = rows.stacked()
    np.testing.assert_array_equal(stacked, array)
    assert not np.shares_memory(stacked, array)  # a copy: the step may write it
    holders[1].value[2] = -1.0  # a row changed in place is the array changed
    assert rows.stacked()[1, 2] == -1.0 and rows.whole


def test_a_holder_given_a_value_holds_its_own_until_the_next_hand_out():
    holders = [_Holder(np.zeros(2)) for _ in range(3)]
    rows = HeldRows(holders, "value")
    first = np.arange(6.0).reshape(3, 2)
    rows.hand_out(first)
    holders[2].value = np.array([7.0, 8.0])
    assert not rows.whole and rows.detached == {2}
    np.testing.assert_array_equal(rows.stacked(), [[0, 1], [2, 3], [7, 8]])
    first[2] = -5.0  # no longer its row
    np.testing.assert_array_equal(holders[2].value, [7.0, 8.0])
    second = np.ones((3, 2))
    rows.hand_out(second)  # bound again
    assert rows.whole
    np.testing.assert_array_equal(holders[2].value, [1.0, 1.0])
    assert np.shares_memory(holders[2].value, second)


def test_a_holder_that_is_not_of_a_held_class_stays_its_own():
    holders = [_Holder(np.zeros(2)), _Other(np.full(2, 4.0))]
    rows = HeldRows(holders, "value")
    rows.hand_out(np.ones((2, 2)))
    assert not rows.whole and rows.detached == {1}
    np.testing.assert_array_equal(rows.stacked(), [[1, 1], [4, 4]])


def test_rows_of_a_sequence_and_the_class_attribute():
    holders = [_Holder(None), _Holder(None)]
    rows = HeldRows(holders, "value")
    rows.hand_out(["a", "b"])  # (a ResultBatch: each read made from its row)
    assert [h.value for h in holders] == ["a", "b"]
    with pytest.raises(AttributeError):
        _Holder.value  # noqa: B018  (no default: a dataclass field of it has none)
    assert not hasattr(_Holder.__new__(_Holder), "value")  # never set: no value, as plain
