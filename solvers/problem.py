"""The QP that every solver takes and the result that every solver returns.

The problem is the simplified dual network's form (paper eq. 13, docs/DESIGN.md §2)::

    minimise    1/2 x' W x + c' x
    subject to  l <= E x <= h

with two-sided rows: ``l[i] = -inf`` or ``h[i] = +inf`` drops that side of row ``i`` and
``l[i] == h[i]`` makes it an equality row.

Multiplier convention (the SDN's, used by every backend): ``z`` is the network's state at
equilibrium, so that ``W x + c = E' z``. A row at its lower bound has ``z[i] >= 0``, a row at
its upper bound ``z[i] <= 0``, an inactive row ``z[i] == 0``. OSQP's ``y`` is ``-z``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from formcli.lazy import MadeWhenRead


@dataclass(frozen=True)
class QP:
    """A strictly convex QP ``min 1/2 x'Wx + c'x  s.t.  l <= Ex <= h``.

    Parameters
    ----------
    W : ndarray, shape (n, n)
        Symmetric positive definite Hessian.
    c : ndarray, shape (n,)
        Linear cost.
    E : ndarray, shape (p, n)
        Constraint matrix, one row per neuron of the network.
    l, h : ndarray, shape (p,)
        Lower and upper row bounds; entries may be ``-inf`` / ``+inf``.
    """

    W: np.ndarray
    c: np.ndarray
    E: np.ndarray
    l: np.ndarray
    h: np.ndarray

    def __post_init__(self) -> None:
        # Floats of consistent shapes, copied into one C-contiguous block (``pack``) of
        # which the attributes are views (what compiled solvers take; the SDN takes the
        # block whole), then checked on the block.
        W = np.asarray(self.W, dtype=float)
        c = np.asarray(self.c, dtype=float).reshape(-1)
        n = c.size
        E = np.asarray(self.E, dtype=float).reshape(-1, n)
        p = E.shape[0]
        l = _vector(self.l, p)
        h = _vector(self.h, p)
        if W.shape != (n, n):
            raise ValueError(f"W must have shape ({n}, {n}) to match c, got {W.shape}")
        packed, W, c, E, l, h = pack(W, c, E, l, h)
        # One reduction for W, c and E together (this runs for every robot at every step):
        # a NaN anywhere makes the sum NaN, an infinity makes it infinite (or NaN).
        wce = packed[: n * n + n + p * n]
        if not np.isfinite(wce.sum()) and not np.isfinite(wce).all():
            raise ValueError("W, c and E must be finite")
        gap = l - h  # NaN only where one is NaN, or both are the same infinity
        if np.isnan(gap).any() and (np.isnan(l).any() or np.isnan(h).any()):
            raise ValueError("l and h must not contain NaN")
        if (gap > 0).any():
            raise ValueError("every lower bound l must be <= its upper bound h")
        object.__setattr__(self, "_packed", packed)
        object.__setattr__(self, "W", W)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "E", E)
        object.__setattr__(self, "l", l)
        object.__setattr__(self, "h", h)

    #: The arrays in one flat block (``pack``): ``W``, ``c``, ``E`` (both row-major), ``l``,
    #: ``h``, of which the five attributes are views (made by ``QP(...)``; None for
    #: ``QP.trusted``). The SDN's compiled solve takes this block whole.
    _packed = None

    def __reduce__(self) -> tuple:
        # (the default would unpickle the views as copies, apart from the block)
        arrays = (self.W, self.c, self.E, self.l, self.h)
        return (QP, arrays) if self._packed is not None else (QP.trusted, arrays)

    @classmethod
    def trusted(
        cls, W: np.ndarray, c: np.ndarray, E: np.ndarray, l: np.ndarray, h: np.ndarray
    ) -> QP:
        """A QP of arrays its caller has already checked, kept as given (no validation).

        For builders that produce float arrays of consistent shapes and have made the
        checks of ``QP(...)`` themselves (the closed loop's batched MPC); anything else
        should call ``QP(...)``.
        """
        qp = object.__new__(cls)
        object.__setattr__(qp, "__dict__", {"W": W, "c": c, "E": E, "l": l, "h": h})
        return qp

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return self.c.size

    @property
    def p(self) -> int:
        """Number of constraint rows (neurons)."""
        return self.E.shape[0]

    def objective(self, x: np.ndarray) -> float:
        """Cost ``1/2 x'Wx + c'x`` at ``x`` (shape (n,))."""
        return float(0.5 * x @ self.W @ x + self.c @ x)


def pack(
    W: np.ndarray, c: np.ndarray, E: np.ndarray, l: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, ...]:
    """``W`` (n, n), ``c`` (n,), ``E`` (p, n), ``l``, ``h`` (p,) copied into one flat block
    of ``n n + n + p n + 2 p`` floats (``W`` and ``E`` row-major), and views of it shaped as
    given: ``(block, W, c, E, l, h)``."""
    n = c.shape[0]
    p = l.shape[0]
    block = block_of(W, c, E, l, h)
    at = n * n + n
    return (
        block,
        block[: n * n].reshape(n, n),
        block[n * n : at],
        block[at : at + p * n].reshape(p, n),
        block[at + p * n : at + p * n + p],
        block[at + p * n + p :],
    )


def block_of(
    W: np.ndarray, c: np.ndarray, E: np.ndarray, l: np.ndarray, h: np.ndarray
) -> np.ndarray:
    """The flat block of ``pack`` alone (no views): for a ``QP.trusted``, which has none."""
    return np.concatenate((W.reshape(-1), c, E.reshape(-1), l, h), dtype=float)


def pack_stacked(count: int, n: int, p: int) -> tuple[np.ndarray, ...]:
    """An empty block of ``count`` QPs of ``n`` variables and ``p`` rows, each packed as
    ``pack`` packs one (a row of ``n n + n + p n + 2 p`` floats), and the stacked views of
    it to fill: ``(block (count, K), W (count, n, n), c (count, n), E (count, p, n), l,
    h (count, p))``. Stacked QPs written into these views are the block the SDN's batched
    solve takes whole (``stacked_block``), with no copy."""
    nn, pn = n * n, p * n
    block = np.empty((count, nn + n + pn + 2 * p))
    return (
        block,
        block[:, :nn].reshape(count, n, n),
        block[:, nn : nn + n],
        block[:, nn + n : nn + n + pn].reshape(count, p, n),
        block[:, nn + n + pn : nn + n + pn + p],
        block[:, nn + n + pn + p :],
    )


def stacked_block(
    W: np.ndarray, c: np.ndarray, E: np.ndarray, l: np.ndarray, h: np.ndarray
) -> np.ndarray | None:
    """The block (count, K) of ``pack_stacked`` of which ``W``, ``c``, ``E``, ``l``, ``h``
    are the views (or the first rows of them), when they are: each array at its place in
    every row, of one array's memory; else None (the caller packs them itself)."""
    arrays = (W, c, E, l, h)
    if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrays):
        return None
    if W.ndim != 3 or c.ndim != 2 or E.ndim != 3 or l.ndim != 2 or h.ndim != 2:
        return None
    count, n = c.shape
    p = l.shape[1]
    if W.shape != (count, n, n) or E.shape != (count, p, n) or h.shape != (count, p):
        return None
    if count == 0 or n == 0:
        return None
    width = n * n + n + p * n + 2 * p
    row = width * 8  # (float64)
    start = W.__array_interface__["data"][0]
    offsets = (0, n * n, n * n + n, n * n + n + p * n, n * n + n + p * n + p)
    strides = ((row, n * 8, 8), (row, 8), (row, n * 8, 8), (row, 8), (row, 8))
    for a, offset, expected in zip(arrays, offsets, strides, strict=True):
        if a.__array_interface__["data"][0] != start + 8 * offset:
            return None
        # (the stride of an axis of length 1 is never used: numpy may set it to anything)
        if any(s != e for s, e, d in zip(a.strides, expected, a.shape, strict=True) if d > 1):
            return None
    root = W
    while isinstance(root.base, np.ndarray):
        root = root.base
    if not (root.flags.c_contiguous and root.dtype == np.float64):
        return None
    for a in arrays[1:]:
        other = a
        while isinstance(other.base, np.ndarray):
            other = other.base
        if other is not root:
            return None
    flat = root.reshape(-1)
    first, rest = divmod(start - flat.__array_interface__["data"][0], 8)
    if rest or first < 0 or first % width or first + count * width > flat.size:
        return None
    return flat[first : first + count * width].reshape(count, width)


def _vector(values: object, size: int) -> np.ndarray:
    """``values`` as a float vector of ``size`` (a scalar is broadcast; ``pack`` copies)."""
    if isinstance(values, np.ndarray) and values.shape == (size,) and values.dtype == float:
        return values
    return np.broadcast_to(np.asarray(values, dtype=float), (size,))


@dataclass
class Result:
    """What a solver returns for one QP.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Primal solution (the network's output ``v``).
    z : ndarray, shape (p,)
        Row multipliers in the SDN convention (see module docstring).
    converged : bool
        True only when ``residual`` is within the solver's stated tolerance.
    status : str
        ``"solved"``, ``"max_iter"``, ``"infeasible"``, ``"error"`` ... (backend specific
        beyond ``"solved"``).
    iterations : int
        Solver iterations (network integration steps for the SDN).
    residual : float
        The optimality residual the solver's stopping test used (see the solver's docstring).
    solve_time : float
        Wall-clock seconds spent inside ``solve``.
    info : dict
        Backend-specific extras.
    """

    x: np.ndarray
    z: np.ndarray
    converged: bool
    status: str
    iterations: int
    residual: float
    solve_time: float
    info: dict = field(default_factory=dict)


class ResultBatch(MadeWhenRead[Result]):
    """The results of B QPs of one shape solved in one call: a sequence of ``Result`` that
    holds their fields as arrays and makes each ``Result`` when it is first read (a fleet of
    10,000 robots reads the arrays, not 10,000 objects a step).

    Parameters
    ----------
    x, z : ndarray, shapes (B, n), (B, p)
        Every QP's primal solution and multipliers (rows of the ``Result`` the same numbers).
    converged : ndarray of bool, shape (B,)
    iterations : ndarray of int, shape (B,)
    residual, solve_time : ndarray, shape (B,)
        As ``Result``'s fields (s for ``solve_time``).
    make : callable
        ``make(i)`` -> the ``Result`` of QP ``i``, with the fields above (called once per
        ``i``; its ``solve_time`` is set from ``solve_time[i]``).

    The arrays are the items' fields where ``converged`` (whose status is ``"solved"``); read
    an item for the whole report of any other QP.
    """

    __slots__ = ("x", "z", "converged", "iterations", "residual", "solve_time", "_make_result")

    def __init__(
        self,
        x: np.ndarray,
        z: np.ndarray,
        converged: np.ndarray,
        iterations: np.ndarray,
        residual: np.ndarray,
        solve_time: np.ndarray,
        make: Callable[[int], Result],
    ) -> None:
        self.x, self.z = x, z
        self.converged, self.iterations = converged, iterations
        self.residual, self.solve_time = residual, solve_time
        self._make_result = make
        super().__init__(len(converged))

    def _make(self, index: int) -> Result:
        result = self._make_result(index)
        result.solve_time = float(self.solve_time[index])
        return result

    def __add__(self, other: Sequence[Result]) -> list[Result]:  # (as a list of results)
        return [*self, *other]

    def __radd__(self, other: Sequence[Result]) -> list[Result]:
        return [*other, *self]

    @property
    def all_converged(self) -> bool:
        """Whether every QP converged (then every status is ``"solved"``)."""
        return bool(self.converged.all())

    def replaced(self, results: dict[int, Result]) -> ResultBatch:
        """This batch with the results at some indices replaced (each of this batch's
        shape): its arrays copied and their rows rewritten, the other items this batch's."""
        x, z = self.x.copy(), self.z.copy()
        columns = [a.copy() for a in (self.converged, self.iterations)]
        residual, solve_time = self.residual.copy(), self.solve_time.copy()
        for i, result in results.items():
            x[i], z[i] = result.x, result.z
            columns[0][i], columns[1][i] = result.converged, result.iterations
            residual[i], solve_time[i] = result.residual, result.solve_time
        out = ResultBatch(x, z, *columns, residual, solve_time, self.__getitem__)
        out._set(results)
        return out


def primal_residual(qp: QP, x: np.ndarray) -> float:
    """Largest bound violation ``max_i dist(E_i x, [l_i, h_i])`` (row units)."""
    Ex = qp.E @ x
    return float(np.max(np.maximum(qp.l - Ex, 0.0) + np.maximum(Ex - qp.h, 0.0), initial=0.0))


def dual_residual(qp: QP, x: np.ndarray, z: np.ndarray) -> float:
    """Stationarity error ``||W x + c - E' z||_inf`` (cost units per variable unit)."""
    return float(np.max(np.abs(qp.W @ x + qp.c - qp.E.T @ z), initial=0.0))


def duality_gap(qp: QP, x: np.ndarray, z: np.ndarray) -> float:
    """``|x'Wx + c'x - (l'z+ - h'z-)|``, with ``z+ = max(z, 0)`` and ``z- = max(-z, 0)``.

    This is qpbenchmark's duality gap written for two-sided rows. An infinite bound with a
    zero multiplier contributes nothing; with a nonzero one the gap is infinite.
    """
    zp = np.maximum(z, 0.0)
    zm = np.maximum(-z, 0.0)
    with np.errstate(invalid="ignore"):
        lower = np.where(zp > 0, qp.l * zp, 0.0)
        upper = np.where(zm > 0, qp.h * zm, 0.0)
    dual_bound = float(np.sum(lower) - np.sum(upper))
    return float(abs(x @ qp.W @ x + qp.c @ x - dual_bound))
