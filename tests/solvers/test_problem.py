"""``solvers.problem``: the QP's one block of arrays (``pack``) and its checks' copies."""

from __future__ import annotations

import pickle

import numpy as np
from formcli.solvers import QP
from formcli.solvers.problem import pack


def _qp_arrays():
    rng = np.random.default_rng(3)
    W = np.eye(3) * 2.0
    return W, rng.standard_normal(3), rng.standard_normal((4, 3)), -np.ones(4), np.ones(4)


def test_a_qp_keeps_its_arrays_as_views_of_one_block():
    W, c, E, l, h = _qp_arrays()
    qp = QP(W=W, c=c, E=E, l=l, h=h)
    block = qp._packed
    assert block.ndim == 1 and block.flags.c_contiguous and block.dtype == float
    assert block.size == 3 * 3 + 3 + 4 * 3 + 2 * 4
    np.testing.assert_array_equal(block, np.concatenate([W.ravel(), c, E.ravel(), l, h]))
    for name, given in zip("WcElh", (W, c, E, l, h), strict=True):
        mine = getattr(qp, name)
        assert np.shares_memory(mine, block) and not np.shares_memory(mine, given)
        np.testing.assert_array_equal(mine, given)


def test_changing_the_given_arrays_does_not_change_the_qp():
    W, c, E, l, h = _qp_arrays()
    qp = QP(W=W, c=c, E=E, l=l, h=h)
    before = qp._packed.copy()
    W[0, 0], c[0], E[0, 0], l[0], h[0] = 9.0, 9.0, 9.0, -9.0, 9.0
    np.testing.assert_array_equal(qp._packed, before)


def test_scalar_and_integer_inputs_are_packed_as_floats():
    qp = QP(W=[[2, 0], [0, 2]], c=[1, 1], E=[[1, 0]], l=0, h=3)
    np.testing.assert_array_equal(qp._packed, [2, 0, 0, 2, 1, 1, 1, 0, 0, 3])
    assert qp._packed.dtype == float


def test_pickle_keeps_the_block_and_its_views():
    qp = QP(*_qp_arrays())
    again = pickle.loads(pickle.dumps(qp))
    np.testing.assert_array_equal(again._packed, qp._packed)
    for name in "WcElh":
        assert np.shares_memory(getattr(again, name), again._packed)


def test_a_trusted_qp_has_no_block_and_unpickles_as_trusted():
    W, c, E, l, h = _qp_arrays()
    qp = QP.trusted(W, c, E, l, h)
    assert qp._packed is None
    again = pickle.loads(pickle.dumps(qp))
    assert again._packed is None
    np.testing.assert_array_equal(again.E, E)


def test_pack_returns_the_block_and_views_shaped_as_given():
    W, c, E, l, h = _qp_arrays()
    block, *views = pack(W, c, E, l, h)
    for view, given in zip(views, (W, c, E, l, h), strict=True):
        assert view.shape == given.shape and np.shares_memory(view, block)
        np.testing.assert_array_equal(view, given)


def _filled(count: int, n: int, p: int, seed: int = 0) -> tuple:
    from formcli.solvers.problem import pack_stacked

    block, *views = pack_stacked(count, n, p)
    block[...] = np.random.default_rng(seed).normal(size=block.shape)
    return block, views


def test_stacked_views_are_found_to_be_their_block():
    from formcli.solvers.problem import stacked_block

    block, views = _filled(5, 3, 4)
    W, c, E, l, h = views
    assert W.shape == (5, 3, 3) and E.shape == (5, 4, 3) and l.shape == h.shape == (5, 4)
    for b in range(5):  # each row packed as pack packs one QP
        np.testing.assert_array_equal(block[b], pack(W[b], c[b], E[b], l[b], h[b])[0])
    found = stacked_block(W, c, E, l, h)
    assert found is not None and np.shares_memory(found, block)
    np.testing.assert_array_equal(found, block)
    first = stacked_block(*(v[:2] for v in views))  # the first rows: the block's first rows
    assert first is not None and first.shape == (2, block.shape[1])
    np.testing.assert_array_equal(first, block[:2])
    one = stacked_block(*(v[3:4] for v in views))  # one row, whose axis 0 stride is unused
    assert one is not None and np.shares_memory(one, block[3])


def test_arrays_that_are_not_one_blocks_views_are_not_taken_for_one():
    from formcli.solvers.problem import pack_stacked, stacked_block

    _, (W, c, E, l, h) = _filled(5, 3, 4)
    _, other = _filled(5, 3, 4, seed=1)
    assert stacked_block(W, c, E, h, l) is None  # l and h swapped
    assert stacked_block(W.copy(), c, E, l, h) is None  # a copy
    assert stacked_block(W, c, E, l, other[4]) is None  # another block's h
    assert stacked_block(W[1:], c[1:], E[1:], l[:-1], h[:-1]) is None  # rows that disagree
    assert stacked_block(W[::2], c[::2], E[::2], l[::2], h[::2]) is None  # every other row
    _, wide = pack_stacked(5, 3, 5)[0], pack_stacked(5, 3, 5)[1:]
    assert stacked_block(wide[0], wide[1], wide[2][:, :4], wide[3][:, :4], wide[4][:, :4]) is None
    assert stacked_block(*(np.stack(list(v)) for v in (W, c, E, l, h))) is None
