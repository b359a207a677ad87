"""Two-sided rows ``l <= E x <= h`` to the ``G x <= g, A x = b`` form, and multipliers back.

Most QP solvers (and qpsolvers' ``Problem``) take one-sided inequalities and equalities. A row
``i`` of ``E`` becomes

- an equality row ``E_i x = l_i`` when ``l_i == h_i`` (finite);
- the inequality ``E_i x <= h_i`` when ``h_i`` is finite, and ``-E_i x <= -l_i`` when ``l_i``
  is finite (a row with both sides finite gives two inequality rows);
- nothing when both sides are infinite (its multiplier is zero).

Multipliers. qpsolvers' (and the usual) convention is ``W x + c + G' u + A' y = 0`` with
``u >= 0``; the SDN's is ``W x + c = E' z``. So for row ``i``: ``z_i = u_lower - u_upper`` on
inequality rows (``z_i >= 0`` at the lower bound, ``<= 0`` at the upper one) and ``z_i = -y_i``
on equality rows. ``multipliers_from_z`` is the inverse (for dual warm starts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .problem import QP


@dataclass(frozen=True)
class Rows:
    """Which rows of ``E`` become which constraints.

    Attributes
    ----------
    p : int
        Number of rows of ``E``.
    eq : ndarray of int, shape (m_eq,)
        Equality rows (``l == h``, finite), in order: the rows of ``A``.
    upper : ndarray of int, shape (m_up,)
        Non-equality rows with a finite ``h``: the first rows of ``G`` (``+E_i``).
    lower : ndarray of int, shape (m_lo,)
        Non-equality rows with a finite ``l``: the last rows of ``G`` (``-E_i``).
    """

    p: int
    eq: np.ndarray
    upper: np.ndarray
    lower: np.ndarray

    @classmethod
    def of(cls, qp: QP) -> Rows:
        """The row split of ``qp``'s bounds."""
        eq = (qp.l == qp.h) & np.isfinite(qp.l)
        upper = np.isfinite(qp.h) & ~eq
        lower = np.isfinite(qp.l) & ~eq
        return cls(qp.p, np.flatnonzero(eq), np.flatnonzero(upper), np.flatnonzero(lower))

    @property
    def m_ineq(self) -> int:
        """Number of inequality rows of ``G``."""
        return self.upper.size + self.lower.size

    @property
    def key(self) -> tuple[int, bytes, bytes, bytes]:
        """Hashable identity of the split (a backend may cache its set-up on it)."""
        return (self.p, self.eq.tobytes(), self.upper.tobytes(), self.lower.tobytes())


def inequality_form(
    qp: QP, rows: Rows
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """``(G, g, A, b)`` with ``G x <= g`` and ``A x = b``; ``None`` for an empty block.

    Returns
    -------
    G : ndarray, shape (m_up + m_lo, n), or None
    g : ndarray, shape (m_up + m_lo,), or None
    A : ndarray, shape (m_eq, n), or None
    b : ndarray, shape (m_eq,), or None
    """
    G = g = A = b = None
    if rows.m_ineq:
        G = np.vstack((qp.E[rows.upper], -qp.E[rows.lower]))
        g = np.concatenate((qp.h[rows.upper], -qp.l[rows.lower]))
    if rows.eq.size:
        A = qp.E[rows.eq]
        b = qp.l[rows.eq].copy()
    return G, g, A, b


def z_from_multipliers(rows: Rows, u: np.ndarray | None, y: np.ndarray | None) -> np.ndarray:
    """SDN multipliers ``z`` (p,) from inequality ``u`` (m_ineq,) and equality ``y`` (m_eq,).

    A missing block (``None``, as backends return for an empty one) counts as zeros.
    """
    z = np.zeros(rows.p)
    if rows.m_ineq and u is not None:
        u = np.asarray(u, dtype=float).reshape(-1)
        k = rows.upper.size
        np.subtract.at(z, rows.upper, u[:k])
        np.add.at(z, rows.lower, u[k:])
    if rows.eq.size and y is not None:
        z[rows.eq] = -np.asarray(y, dtype=float).reshape(-1)
    return z


def multipliers_from_z(rows: Rows, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(u, y)`` for ``G`` (m_ineq,) and ``A`` (m_eq,) from SDN multipliers ``z`` (p,).

    The inverse of ``z_from_multipliers`` for multipliers of the right signs: the upper row
    gets ``max(-z, 0)``, the lower row ``max(z, 0)``.
    """
    z = np.asarray(z, dtype=float)
    u = np.concatenate((np.maximum(-z[rows.upper], 0.0), np.maximum(z[rows.lower], 0.0)))
    return u, -z[rows.eq]
