"""The MPC quadratic program for one robot (paper eqs. 8-13 as corrected by docs/DESIGN.md §2).

At step k the controller knows the state ``s(k)`` and the input ``u(k-1)`` applied during the
previous step, and chooses the increments ``du(k), ..., du(k+Nu-1)`` (the input is held after
the control horizon). Cost (9)::

    sum_{j=1..N} ||r(k+j) - y(k+j|k)||_Q^2 + sum_{i=0..Nu-1} ||du(k+i|k)||_R^2

The prediction is linearised about a nominal input sequence (successive linearisation):

``linearise="shifted"`` (default)
    The previous step's optimal increments shifted by one step (real-time iteration). The QP's
    variable ``v`` is the change of the increments against that nominal ``du0``; the penalty
    still applies to the whole increment ``du0 + v``.
``linearise="hold"``
    ``u(k-1)`` held over the horizon, as the paper writes it (``du0 = 0``).

The nominal trajectory ``s0_j`` is propagated with the nonlinear plant; with
``A_j = d step/d s`` and ``B = d step/d tau`` at ``s0_j`` the predicted outputs are
``y_bar = y0 + Phi v``, block (j, i) of ``Phi`` summing ``C A_{j-1} ... A_{t+1} B`` over the
input steps t at which increment i is applied. The QP, in the solver's form::

    minimise 1/2 v'Wv + c'v  s.t.  l <= E v <= h
    W = 2 (Phi' Q~ Phi + R~),    c = -2 Phi' Q~ (r_bar - y0) + 2 R~ du0

``E`` stacks the cumulative-input rows (torque limits), the output rows (pose limits) and the
increment rows (increment limits), two-sided; a group whose limits are all infinite is left
out, so the network has no neuron that can never act.

Soft output limits (``MPCSettings.slack_penalty`` set): limits on the pose that no input can
meet make the QP infeasible, and the network then has no equilibrium. With a penalty, every
output ``j`` with a finite limit gets one slack variable ``s_j`` shared by the whole horizon
(the largest violation of that output over it), and the QP's variable becomes ``[v, s]``::

    y_min_j - s_j <= y_j(k+i|k) <= y_max_j + s_j   (i = 1..N),   s >= 0
    cost += rho s's + rho_1 sum(s)     (rho = slack_penalty, rho_1 = slack_linear_penalty)

The quadratic term keeps the QP strictly convex (``W`` gains ``2 rho I``) and the rows can
always be met, so the network always has its unique equilibrium. ``s_j = 0`` whenever the
hard limits can be met and ``rho_1`` exceeds the sum of the multipliers of output ``j``'s rows
in the hard QP (an exact penalty); with ``rho_1 = 0`` an active limit is exceeded by about
that sum over ``2 rho``, so ``rho`` sets how soft the limit is. The soft
output rows are one-sided (the lower and upper rows differ in the sign of ``s``) and the
``s >= 0`` rows come last.

Safety rows (``predict_many``'s ``safety``, built by ``avoidance``): the speed and turn-rate
limits, the separation from the neighbours and the clearance from the obstacles, after the
increment rows, each group with one slack of exact L1 penalty; a robot's QP carries only the
slack columns its rows use (a row its nominal plan meets stays hard), so QPs of one step may
differ in size. ``avoidance``'s docstring has the rows.

Every QP, of one robot (``predict``) or of a whole formation at one step (``predict_many``),
is built by the compiled ``rollout.step_qps`` (rollout, cost, torque and increment rows) and,
when there are output limits, the output rows added here from its ``y0`` and ``Phi``: one
piece of code, so a robot's QP is the same to the last bit however it is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from formcli.lazy import MadeWhenRead
from formcli.model.held_rows import HeldRow
from formcli.model.robot import INPUT_SIZE, OUTPUT_SIZE, RobotParams
from formcli.model.rollout import step_qps
from formcli.solvers import QP, Result
from formcli.solvers.problem import pack_stacked

if TYPE_CHECKING:
    from formcli.model.avoidance import StepSafety

#: Largest reference turn rate the speed terms track (rad/s): a sharp corner of a waypoint
#: path is a step of the heading, not a turn rate to follow.
OMEGA_REFERENCE_LIMIT = 1.0


@dataclass(frozen=True)
class MPCSettings:
    """Horizons, weights and limits of one robot's MPC.

    Parameters
    ----------
    horizon : int
        Prediction horizon N (steps).
    control_horizon : int
        Control horizon Nu (steps), ``1 <= Nu <= N``.
    Q : ndarray, shape (3,)
        Diagonal output weight on ``[x, y, psi]`` errors (1/m², 1/m², 1/rad²).
    R : ndarray, shape (2,)
        Diagonal weight on torque increments (1/(N·m)²).
    tau_min, tau_max : ndarray, shape (2,)
        Torque limits (N·m), may be infinite.
    dtau_min, dtau_max : ndarray, shape (2,)
        Torque increment limits per step (N·m), may be infinite.
    y_min, y_max : ndarray, shape (3,)
        Pose limits (m, m, rad), may be infinite.
    linearise : {"shifted", "hold"}
        Nominal input sequence for the linearisation.
    slack_penalty : float or None
        None: the pose limits are hard. A positive value makes them soft, with this weight
        on the squared slack (see the module docstring).
    slack_linear_penalty : float
        Weight on the sum of the slacks (soft limits only), >= 0.
    move_starts : tuple of int or None
        Steps of the horizon at which the Nu moves (increments) take effect, the input held
        between them (move blocking): ``0 = s_0 < s_1 < ... < s_{Nu-1} < N``. None: steps
        ``0 .. Nu-1`` (no blocking, the paper's). :func:`spread_starts` spreads them.
    error_frame : {"world", "slot"}
        ``world``: ``Q`` weighs the x, y and heading errors. ``slot``: ``Q`` weighs the
        along-track, cross-track and heading errors in the frame of each reference pose.
    speed_weights : ndarray, shape (2,)
        Weights on the speed and turn-rate errors (1/(m/s)², 1/(rad/s)²) at every step of
        the horizon, against the reference's own (finite differences of its poses).
    terminal_weights : ndarray, shape (5,)
        Extra weights on the last predicted state: the pose errors (in ``error_frame``),
        the speed and the turn-rate errors.
    sqp_iterations : int
        QPs per step: after the first, the step's QP is built again about the new plan
        until its answer changes no torque by more than ``sqp_tolerance`` (N·m).
    sqp_tolerance : float
        N·m.
    """

    horizon: int
    control_horizon: int
    Q: np.ndarray
    R: np.ndarray
    tau_min: np.ndarray
    tau_max: np.ndarray
    dtau_min: np.ndarray
    dtau_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    linearise: str = "shifted"
    slack_penalty: float | None = None
    slack_linear_penalty: float = 0.0
    move_starts: tuple[int, ...] | None = None
    error_frame: str = "world"
    speed_weights: np.ndarray = field(default_factory=lambda: np.zeros(2))
    terminal_weights: np.ndarray = field(default_factory=lambda: np.zeros(5))
    sqp_iterations: int = 1
    sqp_tolerance: float = 1e-4

    def __post_init__(self) -> None:
        # Everything of the QP that depends on the settings alone, built once: the per-step
        # builder then only fills in vectors (it runs for every robot at every step).
        N, Nu, m = self.horizon, self.control_horizon, INPUT_SIZE
        derived = {
            "r_diag": np.tile(self.R, Nu),
            "cumulative": np.kron(np.tril(np.ones((Nu, Nu))), np.eye(m)),
            "tau_rows": bool(np.any(np.isfinite(self.tau_min) | np.isfinite(self.tau_max))),
            "y_rows": bool(np.any(np.isfinite(self.y_min) | np.isfinite(self.y_max))),
            "dtau_rows": bool(np.any(np.isfinite(self.dtau_min) | np.isfinite(self.dtau_max))),
            "tau_bounds": (np.tile(self.tau_min, Nu), np.tile(self.tau_max, Nu)),
            "y_bounds": (np.tile(self.y_min, N), np.tile(self.y_max, N)),
            "dtau_bounds": (np.tile(self.dtau_min, Nu), np.tile(self.dtau_max, Nu)),
        }
        derived["soft"] = (
            np.zeros(0, dtype=int)
            if self.slack_penalty is None
            else np.flatnonzero(np.isfinite(self.y_min) | np.isfinite(self.y_max))
        )
        # Without output rows E does not change between steps; shared by every QP built from
        # these settings (solvers treat QP arrays as read-only).
        static = [derived["cumulative"]] if derived["tau_rows"] else []
        static += [np.eye(Nu * m)] if derived["dtau_rows"] else []
        derived["static_E"] = np.vstack(static) if static else np.zeros((0, Nu * m))
        # the torque and increment limits as rollout.step_qps takes them, (4, Nu*m)
        derived["bounds"] = np.array([*derived["tau_bounds"], *derived["dtau_bounds"]], float)
        derived["static_E_stacks"] = {}  # R -> static_E stacked R times (predict_many)
        starts = tuple(range(Nu)) if self.move_starts is None else tuple(self.move_starts)
        if len(starts) != Nu or starts[0] != 0 or any(np.diff(starts) <= 0):
            raise ValueError(f"move_starts must be {Nu} increasing steps from 0 (got {starts})")
        if starts[-1] >= N:
            raise ValueError(f"move_starts must be below the horizon {N} (got {starts})")
        derived["starts"] = np.array(starts, dtype=np.int64)
        derived["shift"] = _shift_ranges(starts)
        object.__setattr__(self, "_derived", derived)

    @property
    def shift(self) -> np.ndarray | None:
        """``derived["shift"]`` with move blocking, None without (``nominal_increments``)."""
        return None if self.move_starts is None else self._derived["shift"]

    @property
    def derived(self) -> dict:
        """Settings-only parts of the QP (weights tiled over the horizons, constant rows)."""
        return self._derived


@dataclass(frozen=True)
class Prediction:
    """The QP of one step and what it was built from.

    Attributes
    ----------
    qp : QP
    du0 : ndarray, shape (Nu*2,)
        Nominal increments the QP's ``v`` is measured against.
    y0 : ndarray, shape (N*3,)
        Nominal predicted outputs.
    Phi : ndarray, shape (N*3, Nu*2)
        Sensitivity of the predicted outputs to ``v``.

    The QP's variable is ``v`` (Nu*2,), followed by the slacks of soft output limits.
    """

    qp: QP
    du0: np.ndarray
    y0: np.ndarray
    Phi: np.ndarray
    slack_kinds: tuple[str, ...] = ()  # each slack column's group: "output" or avoidance.KINDS

    def increments(self, result: Result) -> np.ndarray:
        """The change ``v`` of the increments (Nu*2,) in a solver's ``result``."""
        return result.x[: self.du0.size]

    def slack(self, result: Result) -> np.ndarray:
        """The slacks of the soft output limits in ``result`` (empty for hard limits)."""
        start = self.du0.size
        return result.x[start : start + self.slack_kinds.count("output")]

    def safety_slack(self, result: Result) -> dict[str, float]:
        """The slack of each safety row group in ``result`` (``avoidance.KINDS``; m/s, rad/s,
        m, m), only the groups this QP has."""
        start = self.du0.size
        return {
            kind: float(result.x[start + i])
            for i, kind in enumerate(self.slack_kinds)
            if kind != "output"
        }


def predict(
    params: RobotParams,
    settings: MPCSettings,
    dt: float,
    state: np.ndarray,
    u_prev: np.ndarray,
    du0: np.ndarray,
    reference: np.ndarray,
    safety: StepSafety | None = None,
) -> Prediction:
    """Build the MPC QP at ``state`` (5,): ``predict_many`` of one robot, its QP checked.

    Parameters
    ----------
    params, settings, dt
        Robot, MPC settings and sample time (s).
    state : ndarray, shape (5,)
    u_prev : ndarray, shape (2,)
        Torques applied during the previous step.
    du0 : ndarray, shape (Nu*2,)
        Nominal increments (zeros for ``linearise="hold"``).
    reference : ndarray, shape (N, 3) or (N + 1, 3)
        Poses to track at steps k+1 .. k+N, after the pose to be at now when N + 1 rows are
        given. The speed terms of the formation cost need that pose (the reference's speed
        over the first step); without it, it is extrapolated back from the first two.
    safety : StepSafety, optional
        The safety rows' inputs of this one robot (``avoidance``); None: no safety rows.

    Raises
    ------
    ValueError
        The QP has entries that are not finite (``QP``'s checks).
    """
    reference = np.asarray(reference, dtype=float)
    references = np.zeros((1, settings.horizon + 1, OUTPUT_SIZE))
    if len(reference) == settings.horizon + 1:
        references[0] = reference
    else:
        references[0, 1:] = reference
        if len(reference) > 1:
            references[0, 0] = 2 * reference[0] - reference[1]
    (prediction,) = predict_many(
        np.array([params.constants()]),
        settings,
        dt,
        np.array([state], dtype=float),
        np.array([u_prev], dtype=float),
        np.array([du0], dtype=float),
        references,
        safety,
    ).predictions
    qp = prediction.qp
    checked = QP(W=qp.W, c=qp.c, E=qp.E, l=qp.l, h=qp.h)
    return Prediction(
        checked, prediction.du0, prediction.y0, prediction.Phi, prediction.slack_kinds
    )


def predict_many(
    consts: np.ndarray,
    settings: MPCSettings,
    dt: float,
    states: np.ndarray,
    u_prev: np.ndarray,
    du0: np.ndarray,
    references: np.ndarray,
    safety: StepSafety | None = None,
) -> StepQPs:
    """The MPC QPs of R robots of one settings at one step, built by one compiled call.

    Every QP, one robot's (``predict``) or a whole formation's (``closed_loop``), is built
    here, so that both give the same numbers on every CPU.

    Parameters
    ----------
    consts : ndarray, shape (R, 4)
        ``RobotParams.constants()`` of each robot.
    settings, dt
        MPC settings and sample time (s).
    states : ndarray, shape (R, 5)
    u_prev : ndarray, shape (R, 2)
        Torques applied during the previous step.
    du0 : ndarray, shape (R, Nu*2)
        Nominal increments.
    references : ndarray, shape (R, N + 1, 3)
        Row 0 the pose to be at now (only checked to be finite), rows 1..N the poses to
        track at steps k+1 .. k+N.
    safety : StepSafety, optional
        The safety rows' inputs of these R robots (``avoidance.FleetSafety.step``).

    Returns
    -------
    StepQPs
        One prediction per robot, their QPs not checked (``QP.trusted``) but flagged.
    """
    d = settings.derived
    W, c, lower, upper, y0, Phi, rates0, Phi_rates, finite = step_qps(
        consts,
        dt,
        states,
        u_prev,
        du0,
        references,
        d["r_diag"],
        d["bounds"],
        d["tau_rows"],
        d["dtau_rows"],
        d["starts"],
        settings.error_frame == "slot",
        settings.Q,
        settings.speed_weights,
        settings.terminal_weights,
        OMEGA_REFERENCE_LIMIT,
    )
    if not d["y_rows"] and not d["soft"].size and safety is None:  # E is the same at every step
        E = d["static_E"]
        stacks = d["static_E_stacks"]
        if len(W) not in stacks:
            stacks[len(W)] = np.ascontiguousarray(np.broadcast_to(E, (len(W), *E.shape)))
        arrays = (W, c, stacks[len(W)], lower, upper)
        predictions = Predictions(du0, y0, Phi, ((np.arange(len(W)), arrays, ()),))
        return StepQPs(predictions, finite, arrays, y0, Phi, du0, ())
    with np.errstate(invalid="ignore"):  # inf - inf of a robot that is not finite
        arrays, kinds, used, rows_finite, block = _with_rows(
            settings, W, c, lower, upper, y0, Phi, rates0, Phi_rates, safety
        )
        W, c, E, lower, upper = arrays
        if rows_finite is not None:  # every row already checked (step_qps, the rows' kernel)
            finite &= rows_finite
        else:
            finite &= (
                _all_finite(E)
                & ~np.any(np.isnan(lower) | np.isnan(upper), axis=1)
                & np.all(lower <= upper, axis=1)
            )
    if used.all():  # every robot's rows use every slack built (the common case): one group
        predictions = Predictions(du0, y0, Phi, ((np.arange(len(W)), arrays, kinds),))
        return StepQPs(predictions, finite, arrays, y0, Phi, du0, kinds, block)
    nv = du0.shape[1]
    base = E.shape[1] - len(kinds)  # the rows before the slacks' s >= 0 rows
    groups = []
    # Robots that use the same slack columns are cut together (a few patterns per step):
    # one gather per pattern instead of one per robot. Patterns in the order of
    # ``np.unique(used, axis=0)``: each robot's row of ``used`` read as a binary number.
    code = used.astype(np.int64) @ (1 << np.arange(used.shape[1])[::-1]).astype(np.int64)
    codes, which = np.unique(code, return_inverse=True)
    for mask in which.reshape(-1)[None] == np.arange(len(codes))[:, None]:
        idx = np.flatnonzero(mask)
        pattern = used[idx[0]]
        whole = len(codes) == 1  # every robot: no rows to pick
        if pattern.all():
            group = (
                (W, c, E, lower, upper)
                if whole
                else (W[idx], c[idx], E[idx], lower[idx], upper[idx])
            )
            own = kinds
        else:  # the slack columns its rows use, and their s >= 0 rows
            cols = np.concatenate([np.arange(nv), nv + np.flatnonzero(pattern)])
            rows = np.concatenate([np.arange(base), base + np.flatnonzero(pattern)])
            group = (
                W[np.ix_(idx, cols, cols)],
                c[np.ix_(idx, cols)],
                E[np.ix_(idx, rows, cols)],
                lower[np.ix_(idx, rows)],
                upper[np.ix_(idx, rows)],
            )
            own = tuple(k for k, u in zip(kinds, pattern, strict=True) if u)
        groups.append((idx, group, own))
    predictions = Predictions(du0, y0, Phi, tuple(groups))
    if len(groups) <= 1:  # every QP of one shape: the group's arrays are the stack
        arrays, own = (groups[0][1], groups[0][2]) if groups else ((W, c, E, lower, upper), kinds)
        return StepQPs(predictions, finite, arrays, y0, Phi, du0, own)
    return StepQPs(predictions, finite, None, y0, Phi, du0, None)


def _all_finite(E: np.ndarray) -> np.ndarray:
    """Whether every entry of each of the stacked matrices ``E`` (R, p, n) is finite, (R,)
    bool: a NaN or an infinity makes a matrix's sum non-finite, and only the matrices whose
    sum is not (an overflow of finite entries too) are checked entry by entry."""
    sums = np.add.reduce(E.reshape(len(E), -1), axis=1)
    ok = np.isfinite(sums)
    if not ok.all():
        doubt = ~ok
        ok[doubt] = np.all(np.isfinite(E[doubt]), axis=(1, 2))
    return ok


class Predictions(MadeWhenRead[Prediction]):
    """The ``Prediction`` of each of R robots (``predict_many``), each made when first read:
    the fleet's fast path (``ClosedLoop._conclude_all``) reads the stacked arrays instead and
    makes none.

    ``groups``: (robot indices (r,), their QPs' ``(W, c, E, l, h)`` stacked, the QPs' slack
    kinds) per shape of QP.
    """

    __slots__ = ("_du0", "_y0", "_Phi", "_groups", "_where", "_replaced", "_relaid")

    def __init__(self, du0: np.ndarray, y0: np.ndarray, Phi: np.ndarray, groups: tuple) -> None:
        self._du0, self._y0, self._Phi = du0, y0, Phi
        self._groups = groups
        self._where: list[tuple[int, int]] | None = None  # robot -> (group, row), when asked
        self._replaced = False  # some prediction is not its group's (``replaced``)
        self._relaid = False  # some prediction's variables or slacks are not its group's
        super().__init__(len(du0))

    def patterns(self) -> list[tuple[np.ndarray, tuple[str, ...]]] | None:
        """Per group of QPs with the same slack columns, the robots' indices (r,) and the
        slacks' kinds; None when a prediction of another layout replaced one (``replaced``)."""
        if self._relaid:
            return None
        return [(idx, kinds) for idx, _, kinds in self._groups]

    def layouts(self, count: int) -> tuple[list[int], list[tuple[str, ...]]] | None:
        """The first ``count`` QPs' numbers of variables and slack kinds, robot by robot,
        read from the groups (no prediction made); None when a prediction of another layout
        replaced one (``replaced``)."""
        if self._relaid:
            return None
        sizes, kinds_of = [0] * count, [()] * count
        for idx, arrays, kinds in self._groups:
            n = arrays[0].shape[1]
            for j in idx[idx < count].tolist():
                sizes[j], kinds_of[j] = n, kinds
        return sizes, kinds_of

    def by_shape(self, count: int) -> list[tuple[np.ndarray, tuple[np.ndarray, ...]]] | None:
        """The QPs of the first ``count`` robots stacked by shape, read from the groups (no
        prediction made): per (n, p), the robots' indices (r,) and their ``(W, c, E, l, h)``
        stacked in that order (the groups of one shape, which differ in their slacks' kinds
        alone, joined). None when some prediction was replaced (``replaced``)."""
        if self._replaced:
            return None
        shapes: dict[tuple[int, int], list[tuple[np.ndarray, tuple[np.ndarray, ...]]]] = {}
        for idx, arrays, _ in self._groups:
            keep = idx < count
            if not keep.all():
                idx, arrays = idx[keep], tuple(a[keep] for a in arrays)
            if idx.size:
                shapes.setdefault((arrays[0].shape[1], arrays[2].shape[1]), []).append(
                    (idx, arrays)
                )
        return [
            parts[0]
            if len(parts) == 1
            else (
                np.concatenate([idx for idx, _ in parts]),
                tuple(np.concatenate([a[f] for _, a in parts]) for f in range(5)),
            )
            for parts in shapes.values()
        ]

    def shape_count(self, count: int) -> int | None:
        """How many shapes the first ``count`` QPs have (``by_shape``'s length, nothing
        stacked); None when some prediction was replaced."""
        if self._replaced:
            return None
        return len(
            {
                (arrays[0].shape[1], arrays[2].shape[1])
                for idx, arrays, _ in self._groups
                if idx.size and idx.min() < count
            }
        )

    def _layout(self, index: int) -> tuple[int, tuple[str, ...]]:
        """Robot ``index``'s group's number of variables and slack kinds."""
        g, _ = self._whereabouts()[index]
        _, arrays, kinds = self._groups[g]
        return arrays[0].shape[1], kinds

    def _whereabouts(self) -> list[tuple[int, int]]:
        """Robot -> (group, row in it), worked out when first asked."""
        if self._where is None:
            where: list[tuple[int, int]] = [(0, 0)] * len(self)
            for g, (idx, _, _) in enumerate(self._groups):
                for row, i in enumerate(idx.tolist()):
                    where[i] = (g, row)
            self._where = where
        return self._where

    def _make(self, index: int) -> Prediction:
        g, row = self._whereabouts()[index]
        _, (Wg, cg, Eg, lg, hg), own = self._groups[g]
        qp = QP.trusted(Wg[row], cg[row], Eg[row], lg[row], hg[row])
        return Prediction(qp, self._du0[index], self._y0[index], self._Phi[index], own)

    def replaced(self, predictions: dict[int, Prediction]) -> Predictions:
        """These predictions with those at some indices ``predictions`` replaced (robot
        index -> prediction); the others the same, made when read."""
        out = Predictions(self._du0, self._y0, self._Phi, self._groups)
        out._where = self._where
        out._items = list(self._items)
        out._set(predictions)
        out._replaced = self._replaced or bool(predictions)
        out._relaid = self._relaid or any(
            self._layout(i) != (p.qp.n, p.slack_kinds) for i, p in predictions.items()
        )
        return out


@dataclass
class StepQPs:
    """The QPs of R robots at one step (``predict_many``).

    Attributes
    ----------
    predictions : list of Prediction
        One per robot, in the order of the inputs; their QPs are not checked.
    finite : ndarray of bool, shape (R,)
        Whether each robot's state, references and QP are finite (its QP valid): the QP of a
        robot with False must not be solved.
    """

    predictions: Sequence[Prediction]
    finite: np.ndarray
    _arrays: tuple | None  # W, c, E, l, h already stacked (every QP of the same shape)
    y0: np.ndarray | None = None  # (R, 3N): every prediction's y0, stacked
    Phi: np.ndarray | None = None  # (R, 3N, Nu*2): every prediction's Phi, stacked
    du0: np.ndarray | None = None  # (R, Nu*2): every prediction's du0, stacked
    slack_kinds: tuple[str, ...] | None = None  # every QP's slack kinds, when all alike
    # (R, K): the ``pack_stacked`` block whose views ``_arrays`` are, when they are
    # (``SDNSolver.solve_packed`` reads it in place)
    block: np.ndarray | None = None

    def stacked(self, count: int) -> tuple[np.ndarray, ...]:
        """``(W, c, E, l, h)`` of the first ``count`` QPs stacked along a leading axis
        (C-contiguous: ``SDNSolver.solve_stacked``'s input)."""
        if self._arrays is not None:
            W, c, E, lower, upper = self._arrays
            if count == len(W):
                return W, c, E, lower, upper
            return W[:count], c[:count], E[:count], lower[:count], upper[:count]
        qps = [p.qp for p in self.predictions[:count]]
        return tuple(np.stack([getattr(q, f) for q in qps]) for f in ("W", "c", "E", "l", "h"))

    def same_shape(self, count: int) -> bool:
        """Whether the first ``count`` QPs have one shape (``stacked`` needs it)."""
        if self._arrays is not None:
            return True
        if isinstance(self.predictions, Predictions):
            shapes = self.predictions.shape_count(count)
            if shapes is not None:
                return shapes <= 1
        return len({(p.qp.n, p.qp.p) for p in self.predictions[:count]}) <= 1


def _with_rows(
    settings: MPCSettings,
    W: np.ndarray,
    c: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    y0: np.ndarray,
    Phi: np.ndarray,
    rates0: np.ndarray,
    Phi_rates: np.ndarray,
    safety: StepSafety | None,
) -> tuple[tuple[np.ndarray, ...], tuple[str, ...], np.ndarray, np.ndarray | None, np.ndarray]:
    """The QPs (stacked, R first) of ``step_qps``'s ``W``, ``c`` and torque/increment bounds
    with the output rows (hard, or soft with their slacks) between the torque and increment
    rows, then the safety rows (``avoidance``), then ``s >= 0`` of every slack.

    One piece of code for every soft row: a block is ``lo <= A v + S s <= hi``, ``S`` the
    block's coefficients of the slack columns; the output slacks come first (weights
    ``slack_penalty``, ``slack_linear_penalty``), then the safety groups' (``SLACK_QUADRATIC``,
    ``safety.penalty``). Element-wise arithmetic only, so a robot's QP is the same to the last
    bit in a batch of any size. Returns ``(W, c, E, l, h)``, the slack columns' kinds and
    which of them each robot's rows use, (R, columns) bool: a safety slack no row of a robot
    uses is left out of its QP (``predict_many``), as an unused slack with its large penalty
    only slows solvers down (OSQP took thousands of iterations more on the paper's QPs); one
    that no robot's rows use is not built at all (the common case: no row broken). Last,
    (R,) bool, whether each robot's rows pass ``QP``'s checks, when every row was checked
    where it was made (the torque and increment rows by ``step_qps``, the safety rows by
    their kernel, the slacks' rows constants); None when some row was not (the output rows,
    the obstacle rows): ``predict_many`` then checks the whole QP. Last, the block (R, K)
    of ``pack_stacked`` that ``W`` .. ``h`` are the views of.
    """
    from formcli.model.avoidance import SLACK_QUADRATIC

    count, nv = c.shape
    d = settings.derived
    soft = d["soft"]
    blocks: list[tuple] = []  # (A (R, q, nv), S (R, q, columns) or None, lo (R, q), hi (R, q))
    rows_finite: np.ndarray | None = None
    # (a block's A is (R, q, nv), or (q, nv) when every robot's is the same: it is only
    # written into E, which broadcasts it)
    if d["tau_rows"]:
        blocks.append((d["cumulative"], None, lower[:, :nv], upper[:, :nv]))
    kinds: list[str] = ["output"] * soft.size
    linear = [float(settings.slack_linear_penalty)] * soft.size
    quadratic = [float(settings.slack_penalty or 0.0)] * soft.size
    if soft.size:
        _soft_output_rows(settings, soft, y0, Phi, blocks)
    elif d["y_rows"]:
        blocks.append((Phi, None, d["y_bounds"][0] - y0, d["y_bounds"][1] - y0))
    if d["dtau_rows"]:
        tau_count = nv if d["tau_rows"] else 0
        blocks.append((np.eye(nv), None, lower[:, tau_count:], upper[:, tau_count:]))
    if safety is not None:
        A, safety_S, lo, hi, safety_used, rows_finite = safety.blocks(y0, Phi, rates0, Phi_rates)
        blocks.append((A, None, lo, hi))  # (its slack columns after the output slacks')
        # the safety slacks some robot's rows use (safety_used, (R, groups)): the others
        # are in no QP of the step
        keep = safety_used.any(axis=0)
        if not keep.all():
            safety_S, safety_used = safety_S[:, :, keep], safety_used[:, keep]
        kept = [kind for kind, k in zip(safety.fleet.kinds, keep.tolist(), strict=True) if k]
        kinds += kept
        linear += [safety.fleet.penalty] * len(kept)
        quadratic += [SLACK_QUADRATIC] * len(kept)
    ns = len(kinds)
    # Every QP's W, c, E, l and h written straight into one block, each QP's row packed as
    # the SDN's batched solve takes it (``pack_stacked``: it solves the block in place, no
    # copy): E block by block (each block's A in the variables' columns, its S in the
    # slack columns, zeros elsewhere), then the s >= 0 rows.
    heights = [A.shape[-2] for A, _, _, _ in blocks]
    p = sum(heights) + ns
    block, W_all, c_all, E, lo_cat, hi_cat = pack_stacked(count, nv + ns, p)
    if ns:
        E[...] = 0.0
    top = 0
    for (A, S, lo, hi), height in zip(blocks, heights, strict=True):
        E[:, top : top + height, :nv] = A
        if S is not None:  # the output slacks' rows: zero in the safety columns
            E[:, top : top + height, nv : nv + S.shape[2]] = S
        lo_cat[:, top : top + height] = lo
        hi_cat[:, top : top + height] = hi
        top += height
    if safety is not None and ns:  # the last block: its slacks after the output slacks
        E[:, top - heights[-1] : top, nv + soft.size :] = safety_S
    if ns:  # s >= 0
        E[:, np.arange(top, top + ns), np.arange(nv, nv + ns)] = 1.0
        lo_cat[:, top:] = 0.0
        hi_cat[:, top:] = np.inf
        W_all[...] = 0.0
        W_all[:, np.arange(nv, nv + ns), np.arange(nv, nv + ns)] = 2.0 * np.array(quadratic)
        c_all[:, nv:] = np.array(linear)
    W_all[:, :nv, :nv] = W
    c_all[:, :nv] = c
    used = np.ones((count, ns), dtype=bool)
    if safety is not None:
        used[:, soft.size :] = safety_used
    checked = safety is not None and not soft.size and not d["y_rows"]
    return (
        (W_all, c_all, E, lo_cat, hi_cat),
        tuple(kinds),
        used,
        rows_finite if checked else None,
        block,
    )


def _soft_output_rows(
    settings: MPCSettings, soft: np.ndarray, y0: np.ndarray, Phi: np.ndarray, blocks: list
) -> None:
    """Append the one-sided rows ``Phi_j v + s_j >= y_min_j - y0_j`` and
    ``Phi_j v - s_j <= y_max_j - y0_j`` of every soft output ``j`` over the horizon (stacked
    over robots, R first)."""
    N = settings.horizon
    count = len(y0)
    for slot, j in enumerate(soft):
        out = np.arange(N) * OUTPUT_SIZE + j
        unit = np.zeros((count, N, soft.size))
        unit[:, :, slot] = 1.0
        if np.isfinite(settings.y_min[j]):
            blocks.append(
                (Phi[:, out], unit, settings.y_min[j] - y0[:, out], np.full((count, N), np.inf))
            )
        if np.isfinite(settings.y_max[j]):
            blocks.append(
                (Phi[:, out], -unit, np.full((count, N), -np.inf), settings.y_max[j] - y0[:, out])
            )


def spread_starts(horizon: int, moves: int) -> tuple[int, ...]:
    """``moves`` steps spread over the first half of a ``horizon`` with doubling gaps.

    ``s_i = round(N/2 (2^i - 1) / (2^(Nu-1) - 1))``, each at least one after the one before:
    short blocks where the plan is applied soon, long ones where it is only a forecast.
    N = 60, Nu = 6 gives (0, 1, 3, 7, 15, 30).
    """
    if moves == 1:
        return (0,)
    starts: list[int] = []
    for i in range(moves):
        s = round(horizon / 2 * (2**i - 1) / (2 ** (moves - 1) - 1))
        starts.append(max(s, starts[-1] + 1) if starts else 0)
    return tuple(min(s, horizon - moves + i) for i, s in enumerate(starts))


def _shift_ranges(starts: tuple[int, ...]) -> np.ndarray:
    """For each move b of the next step, the moves ``(first, last]`` of the last plan whose
    sum is its nominal increment: the last plan shifted by one step and sampled at the
    starts, ``U0_b = U_prev(s_b + 1)``. Shape (Nu, 2)."""
    block = [int(np.searchsorted(starts, s + 1, side="right") - 1) for s in starts]
    first = [0] + block[:-1]
    return np.array(list(zip(first, block, strict=True)), dtype=np.int64)


def nominal_increments(
    plans: np.ndarray, linearise: str, shift: np.ndarray | None = None
) -> np.ndarray:
    """``du0`` of plans (..., Nu*2): each shifted by one step, or zeros for "hold".

    ``shift`` (``MPCSettings.derived["shift"]``) for move blocking: move b's nominal is the
    sum of the last plan's moves ``first+1 .. last``; None is the unblocked shift.
    """
    shifted = np.zeros_like(plans)
    if linearise == "hold":
        return shifted
    if shift is None:
        shifted[..., :-INPUT_SIZE] = plans[..., INPUT_SIZE:]
        return shifted
    for b, (first, last) in enumerate(shift):
        for i in range(first + 1, last + 1):
            shifted[..., 2 * b : 2 * b + 2] += plans[..., 2 * i : 2 * i + 2]
    return shifted


class MPCController:
    """One robot's receding-horizon controller.

    ``prepare`` builds the step's QP; ``apply`` takes the solver's answer, returns the torques
    to apply and remembers the plan for the next step's linearisation and warm start.

    Attributes
    ----------
    u_prev : ndarray, shape (2,)
        Torques applied during the last step (N m).
    plan : ndarray, shape (Nu*2,)
        The last optimal increments.
    last_result : Result or None
        The result of the last answer applied (its multipliers warm-start the next QP);
        None before the first.

    A closed loop of many robots holds the three as the rows of its fleet's arrays and its
    step's ``ResultBatch`` (``formcli.model.held_rows``): read, they are the robot's row;
    set, the robot's own.
    """

    u_prev = HeldRow()
    plan = HeldRow()
    last_result = HeldRow()

    def __init__(
        self,
        params: RobotParams,
        settings: MPCSettings,
        dt: float,
        u_initial: np.ndarray | None = None,
    ) -> None:
        self.params = params
        self.settings = settings
        self.dt = dt
        self.u_prev = np.zeros(INPUT_SIZE) if u_initial is None else np.asarray(u_initial, float)
        self.plan = np.zeros(settings.control_horizon * INPUT_SIZE)  # last optimal increments
        self.last_result: Result | None = None

    def nominal_increments(self) -> np.ndarray:
        """``du0``, shape (Nu*2,): the last plan shifted by one step, or zeros for "hold"."""
        return nominal_increments(self.plan, self.settings.linearise, self.settings.shift)

    def prepare(
        self, state: np.ndarray, reference: np.ndarray, safety: StepSafety | None = None
    ) -> Prediction:
        """The QP at ``state`` (5,) for ``reference`` poses (N, 3) at steps k+1..k+N, with
        the safety rows of ``safety`` (this robot's, ``avoidance``) when given."""
        return predict(
            self.params,
            self.settings,
            self.dt,
            state,
            self.u_prev,
            self.nominal_increments(),
            reference,
            safety,
        )

    def apply(self, prediction: Prediction, result: Result) -> np.ndarray:
        """Torques (2,) for this step from the solver's ``result`` for ``prediction``."""
        increments = prediction.du0 + prediction.increments(result)
        self.plan = increments
        self.u_prev = self.u_prev + increments[:INPUT_SIZE]
        self.last_result = result
        return self.u_prev.copy()

    def hold(self) -> np.ndarray:
        """Keep the previous torques (2,) and drop the plan (used when no answer is applied)."""
        self.plan = np.zeros_like(self.plan)
        return self.u_prev.copy()
