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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import INPUT_SIZE, OUTPUT_SIZE, RobotParams
from .rollout import rollout, tracking_cost
from .solvers import QP, Result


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

    def __post_init__(self) -> None:
        # Everything of the QP that depends on the settings alone, built once: the per-step
        # builder then only fills in vectors (it runs for every robot at every step).
        N, Nu, m = self.horizon, self.control_horizon, INPUT_SIZE
        derived = {
            "q_diag": np.tile(self.Q, N),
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
        object.__setattr__(self, "_derived", derived)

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

    def increments(self, result: Result) -> np.ndarray:
        """The change ``v`` of the increments (Nu*2,) in a solver's ``result``."""
        return result.x[: self.du0.size]

    def slack(self, result: Result) -> np.ndarray:
        """The slacks of the soft output limits in ``result`` (empty for hard limits)."""
        return result.x[self.du0.size :]


def predict(
    params: RobotParams,
    settings: MPCSettings,
    dt: float,
    state: np.ndarray,
    u_prev: np.ndarray,
    du0: np.ndarray,
    reference: np.ndarray,
) -> Prediction:
    """Build the MPC QP at ``state`` (5,).

    Parameters
    ----------
    params, settings, dt
        Robot, MPC settings and sample time (s).
    state : ndarray, shape (5,)
    u_prev : ndarray, shape (2,)
        Torques applied during the previous step.
    du0 : ndarray, shape (Nu*2,)
        Nominal increments (zeros for ``linearise="hold"``).
    reference : ndarray, shape (N, 3)
        Poses to track at steps k+1 .. k+N.
    """
    N, Nu, m = settings.horizon, settings.control_horizon, INPUT_SIZE
    nominal_inputs = u_prev + np.cumsum(du0.reshape(Nu, m), axis=0)  # (Nu, 2)
    Phi, y0 = rollout(
        params.mass,
        params.wheel_radius,
        params.half_axle,
        params.inertia,
        dt,
        np.ascontiguousarray(state, dtype=float),
        nominal_inputs,
        N,
    )
    W, c = tracking_cost(
        Phi,
        y0,
        np.ascontiguousarray(reference, dtype=float),
        settings.derived["q_diag"],
        settings.derived["r_diag"],
        du0,
    )
    E, lower, upper = _constraints(settings, u_prev, du0, y0, Phi)
    ns = settings.derived["soft"].size
    if ns:  # slack variables of the soft output limits
        n = W.shape[0]
        W = np.block(
            [
                [W, np.zeros((n, ns))],
                [np.zeros((ns, n)), 2.0 * float(settings.slack_penalty) * np.eye(ns)],
            ]
        )
        c = np.concatenate([c, np.full(ns, float(settings.slack_linear_penalty))])
    return Prediction(QP(W=W, c=c, E=E, l=lower, h=upper), du0, y0, Phi)


def _constraints(
    settings: MPCSettings, u_prev: np.ndarray, du0: np.ndarray, y0: np.ndarray, Phi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Nu, m = settings.control_horizon, INPUT_SIZE
    d = settings.derived
    rows, lower, upper = [], [], []
    if d["tau_rows"]:
        nominal = np.tile(u_prev, Nu) + d["cumulative"] @ du0
        rows.append(d["cumulative"])
        lower.append(d["tau_bounds"][0] - nominal)
        upper.append(d["tau_bounds"][1] - nominal)
    soft = d["soft"]
    if soft.size:
        _soft_output_rows(settings, soft, y0, Phi, rows, lower, upper)
    elif d["y_rows"]:
        rows.append(Phi)
        lower.append(d["y_bounds"][0] - y0)
        upper.append(d["y_bounds"][1] - y0)
    if d["dtau_rows"]:
        rows.append(np.eye(Nu * m))
        lower.append(d["dtau_bounds"][0] - du0)
        upper.append(d["dtau_bounds"][1] - du0)
    if not rows:
        return np.zeros((0, Nu * m + soft.size)), np.zeros(0), np.zeros(0)
    if not soft.size and not d["y_rows"]:  # E is then the same at every step
        return d["static_E"], np.concatenate(lower), np.concatenate(upper)
    if soft.size:  # the slack columns: zero on the other rows, then s >= 0
        rows = [r if r.shape[1] > Nu * m else np.pad(r, ((0, 0), (0, soft.size))) for r in rows]
        rows.append(np.hstack([np.zeros((soft.size, Nu * m)), np.eye(soft.size)]))
        lower.append(np.zeros(soft.size))
        upper.append(np.full(soft.size, np.inf))
    return np.vstack(rows), np.concatenate(lower), np.concatenate(upper)


def _soft_output_rows(
    settings: MPCSettings,
    soft: np.ndarray,
    y0: np.ndarray,
    Phi: np.ndarray,
    rows: list,
    lower: list,
    upper: list,
) -> None:
    """Append the one-sided rows ``Phi_j v + s_j >= y_min_j - y0_j`` and
    ``Phi_j v - s_j <= y_max_j - y0_j`` of every soft output ``j`` over the horizon."""
    N = settings.horizon
    for slot, j in enumerate(soft):
        out = np.arange(N) * OUTPUT_SIZE + j
        unit = np.zeros((N, soft.size))
        unit[:, slot] = 1.0
        if np.isfinite(settings.y_min[j]):
            rows.append(np.hstack([Phi[out], unit]))
            lower.append(settings.y_min[j] - y0[out])
            upper.append(np.full(N, np.inf))
        if np.isfinite(settings.y_max[j]):
            rows.append(np.hstack([Phi[out], -unit]))
            lower.append(np.full(N, -np.inf))
            upper.append(settings.y_max[j] - y0[out])


def nominal_increments(plans: np.ndarray, linearise: str) -> np.ndarray:
    """``du0`` of plans (..., Nu*2): each shifted by one step, or zeros for "hold"."""
    shifted = np.zeros_like(plans)
    if linearise != "hold":
        shifted[..., :-INPUT_SIZE] = plans[..., INPUT_SIZE:]
    return shifted


class MPCController:
    """One robot's receding-horizon controller.

    ``prepare`` builds the step's QP; ``apply`` takes the solver's answer, returns the torques
    to apply and remembers the plan for the next step's linearisation and warm start.
    """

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
        return nominal_increments(self.plan, self.settings.linearise)

    def prepare(self, state: np.ndarray, reference: np.ndarray) -> Prediction:
        """The QP at ``state`` (5,) for ``reference`` poses (N, 3) at steps k+1..k+N."""
        return predict(
            self.params,
            self.settings,
            self.dt,
            state,
            self.u_prev,
            self.nominal_increments(),
            reference,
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
