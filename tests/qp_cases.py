"""Generated strictly convex QPs for solver tests: ill-conditioned, infinite bounds, equality rows.

Every QP is feasible by construction: the bounds are placed around ``E x0`` for a random
``x0``, so some rows are active at the optimum and some are not.
"""

from __future__ import annotations

import numpy as np
from formcli.solvers import QP


def random_qp(
    rng: np.random.Generator,
    n: int = 8,
    p: int = 16,
    condition: float = 1e2,
    infinite_fraction: float = 0.2,
    equality_rows: int = 0,
) -> QP:
    """A random QP with ``cond(W) == condition`` (shape n, p rows)."""
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.logspace(0.0, np.log10(condition), n)
    W = (U * eig) @ U.T
    W = 0.5 * (W + W.T)
    c = rng.standard_normal(n) * np.sqrt(condition)
    E = rng.standard_normal((p, n))
    x0 = rng.standard_normal(n)
    Ex0 = E @ x0
    width = rng.uniform(0.05, 1.0, p)
    l = Ex0 - width * rng.uniform(0.0, 1.0, p)
    h = l + width
    drop = rng.uniform(size=p) < infinite_fraction
    side = rng.uniform(size=p) < 0.5
    l[drop & side] = -np.inf
    h[drop & ~side] = np.inf
    if equality_rows:
        rows = rng.choice(p, size=equality_rows, replace=False)
        l[rows] = h[rows] = Ex0[rows]
    return QP(W=W, c=c, E=E, l=l, h=h)


def generated_set(seed: int = 0) -> list[tuple[str, QP]]:
    """The named set the SDN is held to: 12 shapes and conditionings, 3 QPs each."""
    rng = np.random.default_rng(seed)
    cases = []
    for condition in (1e0, 1e2, 1e4, 1e6):
        for n, p, eq in ((4, 6, 0), (10, 30, 0), (12, 24, 3)):
            for i in range(3):
                qp = random_qp(rng, n=n, p=p, condition=condition, equality_rows=eq)
                cases.append((f"cond{condition:.0e}-n{n}-p{p}-eq{eq}-{i}", qp))
    return cases


def hard_set(count: int = 40, seed: int = 1) -> list[tuple[str, QP]]:
    """``count`` larger QPs like an MPC's with output limits: 8-40 variables, up to 120 rows
    (about 3 per variable), some equality rows and infinite bounds, cond(W) log-uniform
    in [1, 1e6] (the hardest for a dual method: the rows' scaling spreads with it)."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(count):
        n = int(rng.integers(8, 41))
        p = min(120, int(rng.integers(2 * n, 3 * n + 1)))
        eq = int(rng.integers(0, n // 4 + 1))
        condition = float(10.0 ** rng.uniform(0.0, 6.0))
        qp = random_qp(rng, n=n, p=p, condition=condition, infinite_fraction=0.1, equality_rows=eq)
        cases.append((f"hard-{i}-n{n}-p{p}-eq{eq}-cond{condition:.1e}", qp))
    return cases
