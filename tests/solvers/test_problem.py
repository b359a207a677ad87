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
