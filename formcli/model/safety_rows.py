"""The compiled kernels of the safety rows that need no geometry of the obstacles: the speed
and turn-rate limits and the separation from the neighbours of every robot of a step, written
in one pass per robot (``avoidance.StepSafety.blocks`` calls it; the rows are documented
there), and the separation rows' inputs, every robot's neighbours picked from its nearest
robots in one pass (``avoidance.FleetSafety.step``).

It does, element by element, the arithmetic that numpy did on the fleet's arrays (the same
operations in the same order, IEEE multiplies, adds, divides and square roots, no fast math;
a gap's length is the square root of its squares, libm's ``hypot`` only where they over- or
underflow), so a robot's rows do not depend on how many robots are built with it; what it
saves is numpy's dozen passes over (robots, neighbours, check steps, variables)
temporaries. Compiled
at install with the other kernels (``formcli.compiled.aot``).
"""

from __future__ import annotations

import math

import numpy as np

from formcli.compiled import aot
from formcli.model.rollout import njit


@njit(cache=True)
def limit_and_separation_rows(
    Phi: np.ndarray,
    y0: np.ndarray,
    Phi_rates: np.ndarray,
    rates0: np.ndarray,
    limits: np.ndarray,
    checks: np.ndarray,
    speed_limits: np.ndarray,
    turn_limits: np.ndarray,
    others: np.ndarray,
    need: np.ndarray,
    split: np.ndarray,
    own_share: np.ndarray,
    turn_cos: float,
    turn_sin: float,
    columns: np.ndarray,
    slacks: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rows ``lo <= A v + S s <= hi`` of r robots' speed and turn-rate limits (at the
    prediction steps ``limits``) and of their separation from K neighbours (at the check
    steps ``checks``), each row's slack coefficient kept only where the nominal plan
    (``v = 0``) breaks the row (``avoidance``'s module docstring).

    Parameters
    ----------
    Phi, y0 : (r, 3N, n), (r, 3N) nominal poses and their sensitivities
    Phi_rates, rates0 : (r, 2N, n), (r, 2N) nominal speeds and turn rates, sensitivities
    limits : (Nu,) int, steps of the limit rows; checks : (P,) int, steps of the separation
        rows (0: step k+1)
    speed_limits : (r, 2) m/s, [min, max]; turn_limits : (r,) rad/s
    others : (r, K P, 2) the neighbours' predicted positions at the check steps (m)
    need : (r, K) the distance to keep from each (m), NaN for an empty slot
    split : (r, K) bool, keep the own side of the midpoint plane instead
    own_share : (r,) the robot's radius plus half the margin (m)
    turn_cos, turn_sin : the cosine and sine of ``avoidance.SEPARATION_TURN_DEG``
    columns : (3,) int, the slack columns of the speed, turn and robots rows (-1: none)
    slacks : the QP's number of slack columns

    Returns
    -------
    A : (r, 4 Nu + K P, n); S : (r, 4 Nu + K P, slacks); lo, hi : (r, 4 Nu + K P)
    used : (r, slacks) bool, whether some row of the robot has a slack coefficient (not 0)
        in that column: the slacks its QP needs (``mpc._with_rows``)
    finite : (r,) bool, whether every coefficient of the robot's rows is finite and every
        row's ``lo <= hi`` (neither NaN): ``QP``'s checks of them
    """
    count, _, n = Phi.shape
    Nu = limits.size
    P = checks.size
    K = need.shape[1]
    q = 4 * Nu + K * P
    A = np.empty((count, q, n))
    S = np.zeros((count, q, slacks))
    lo = np.empty((count, q))
    hi = np.empty((count, q))
    used = np.zeros((count, slacks), dtype=np.bool_)
    finite = np.empty(count, dtype=np.bool_)
    inf = math.inf
    for i in range(count):
        probe = 0.0  # (see the checks at the end)
        # speed: lower rows, then upper rows; then turn rate the same way
        for kind in range(2):
            if kind == 0:
                low, high = speed_limits[i, 0], speed_limits[i, 1]
            else:
                low, high = -turn_limits[i], turn_limits[i]
            for b in range(Nu):
                at = 2 * limits[b] + kind
                value = rates0[i, at]
                down = 2 * kind * Nu + b
                up = down + Nu
                for j in range(n):
                    coefficient = Phi_rates[i, at, j]
                    A[i, down, j] = coefficient
                    A[i, up, j] = coefficient
                    probe += coefficient * 0.0
                lo[i, down] = low - value
                hi[i, down] = inf
                lo[i, up] = -inf
                hi[i, up] = high - value
                column = columns[kind]
                broken_down = lo[i, down] > 0.0 or hi[i, down] < 0.0
                broken_up = lo[i, up] > 0.0 or hi[i, up] < 0.0
                S[i, down, column] = 1.0 * (1.0 if broken_down else 0.0)
                S[i, up, column] = -1.0 * (1.0 if broken_up else 0.0)
                if broken_down or broken_up:
                    used[i, column] = True
        for kk in range(K):
            active = math.isfinite(need[i, kk])
            keep = need[i, kk] if active else 0.0
            for p in range(P):
                row = 4 * Nu + kk * P + p
                at = 3 * checks[p]
                gx = y0[i, at] - others[i, kk * P + p, 0]
                gy = y0[i, at + 1] - others[i, kk * P + p, 1]
                squares = gx * gx + gy * gy
                # (sqrt of the squares: libm's hypot was a third of the kernel's time; it
                # decides only where the squares over- or underflow, far beyond any fleet)
                if 1e-280 < squares < 1e280:
                    length = math.sqrt(squares)
                else:
                    length = math.hypot(gx, gy)
                if length > 1e-9:
                    nx, ny = gx / length, gy / length
                else:
                    nx, ny = 1.0, 0.0
                tx = turn_cos * nx + turn_sin * ny
                ty = turn_cos * ny - turn_sin * nx
                along = tx * gx + ty * gy  # the gap along the (turned) normal
                hi[i, row] = inf
                if active:
                    for j in range(n):
                        coefficient = tx * Phi[i, at, j] + ty * Phi[i, at + 1, j]
                        A[i, row, j] = coefficient
                        probe += coefficient * 0.0
                    if split[i, kk]:
                        lo[i, row] = own_share[i] - along / 2
                    else:
                        lo[i, row] = keep - along
                else:
                    for j in range(n):
                        A[i, row, j] = 0.0
                    lo[i, row] = -inf
                broken = lo[i, row] > 0.0 or hi[i, row] < 0.0
                S[i, row, columns[2]] = (1.0 if active else 0.0) * (1.0 if broken else 0.0)
                if active and broken:
                    used[i, columns[2]] = True
        # ``QP``'s checks of these rows, so that the caller need not pass over them: every
        # coefficient finite (``probe`` adds each one times zero: NaN after an inf or a NaN;
        # a second pass over A cost 0.3 us a robot of about 1.1) and every lo <= hi
        ok = probe == 0.0
        for row in range(q):
            if not lo[i, row] <= hi[i, row]:  # NaN, or crossed bounds
                ok = False
        finite[i] = ok
    return A, S, lo, hi, used, finite


@njit(cache=True)
def neighbour_inputs(
    near: np.ndarray,
    indices: np.ndarray,
    total: int,
    neighbours: int,
    predicted: np.ndarray,
    checks: np.ndarray,
    radii: np.ndarray,
    margin: float,
    final: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The separation rows' inputs of r robots: each one's first ``neighbours`` entries of
    ``near`` that are robots (below ``total``) other than itself, in ``near``'s order
    (nearest first), their predicted positions at the check steps, the distance to keep from
    each and whether to keep the own side of the midpoint plane (``avoidance``'s docstring).

    Parameters
    ----------
    near : (r, k) int, each robot's nearest robots (``avoidance._nearest``), ``total`` for
        none
    indices : (r,) int, the robots; total : R, the fleet's robots; neighbours : K
    predicted : (R, N, 2) every robot's predicted positions (m)
    checks : (P,) int, the steps of the separation rows (0: step k+1)
    radii : (R,) m; margin : m
    final : (R,) bool, the robots whose ``predicted`` is their plan of this step (solved
        earlier in it), or (0,): none

    Returns
    -------
    others : (r, K P, 2) the neighbours' positions at the check steps, 0 for an empty slot
    need : (r, K) ``r_i + r_j + margin`` (m), NaN for an empty slot
    split : (r, K) bool, not ``final`` of the neighbour (True for an empty slot)
    """
    count = indices.size
    P = checks.size
    others = np.zeros((count, neighbours * P, 2))
    need = np.empty((count, neighbours))
    split = np.empty((count, neighbours), dtype=np.bool_)
    for i in range(count):
        for slot in range(neighbours):
            need[i, slot] = math.nan
            split[i, slot] = True
        me = indices[i]
        slot = 0
        for e in range(near.shape[1]):
            j = near[i, e]
            if j >= total or j == me:
                continue
            if slot == neighbours:
                break
            for p in range(P):
                others[i, slot * P + p, 0] = predicted[j, checks[p], 0]
                others[i, slot * P + p, 1] = predicted[j, checks[p], 1]
            need[i, slot] = radii[me] + radii[j] + margin
            if final.size:
                split[i, slot] = not final[j]
            slot += 1
    return others, need, split


if aot.load() is not None:
    aot.bind(globals(), __name__)
