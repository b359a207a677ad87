"""What a scenario's QPs would cost, and the problems that cannot run (issue 11, row 7).

Checked before the first step (``formcli validate`` and every command that reads a scenario):

- the memory of one robot's QP and the work of one control step of every robot, from the
  QP's dimensions alone (nothing is allocated): each robot's QP has ``n = 2 Nu (+ slacks)``
  variables and ``p`` rows (``2 Nu`` torque rows, ``3 N`` output rows or, when soft, ``N``
  per finite side, ``2 Nu`` increment rows, then the safety rows of :class:`SafetyRows`:
  ``4 Nu`` speed and turn-rate rows, ``P (K + O)`` separation and obstacle rows at the ``P``
  check steps for ``K`` neighbours and ``O`` obstacles, and one slack column per group with
  its ``s >= 0`` row, counted at their most); memory counts the prediction ``Phi``
  (3N x 2Nu), ``W`` (n x n), ``E`` (p x n) and the SDN's ``B`` (n x p), ``M`` and its
  active-set matrix (p x p); work counts ``Phi' Q Phi``, the Cholesky factorisations,
  ``M = E W^-1 E'`` and :data:`ITERATIONS` network steps;
- the condition number of each robot's first QP Hessian (its prediction from the initial
  state, with the safety slacks' diagonal ``2 SLACK_QUADRATIC``): a horizon too long for the
  weights makes the QP numerically singular, and no solver answers it.

The limits are in :mod:`formcli.scenario.limits`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from formcli.errors import counted
from formcli.scenario.limits import (
    FLOP_RATE,
    MAX_CONDITION,
    MAX_QP_BYTES,
    MAX_STEP_FLOP,
    WARN_CONDITION,
)

if TYPE_CHECKING:
    from formcli.scenario.models import MPC, Robot, Safety

ITERATIONS = 10
"""Network steps counted per QP in the estimate of the work (the paper's QPs take 0-3)."""

Issue = tuple[tuple, str]


@dataclass(frozen=True)
class QPSize:
    """One robot's QP at one step: dimensions, memory (bytes) and work (flop)."""

    variables: int
    rows: int
    bytes: float
    flop: float


@dataclass(frozen=True)
class SafetyRows:
    """The safety rows of each robot's QP at their most (``model.avoidance.FleetSafety``):
    every neighbour and obstacle row in use, every slack group with its column.

    Attributes
    ----------
    rows : int
        Speed, turn-rate, separation and obstacle rows (without the slacks' ``s >= 0``).
    slacks : int
        Slack columns, one per group (speed, turn rate, and robots and obstacles when they
        have rows), each with its ``s >= 0`` row.
    """

    rows: int
    slacks: int

    @classmethod
    def of(cls, safety: Safety, robots: int, obstacles: int, mpc: MPC, dt: float) -> SafetyRows:
        """The rows of ``robots`` robots among ``obstacles`` obstacles under ``safety`` and
        ``mpc`` (valid models, ``mpc`` at ``dt`` s), counted as the loop builds them."""
        from formcli.model.avoidance import MAX_OBSTACLES, check_steps

        checks = len(check_steps(safety.lookahead_steps(mpc.horizon, dt)))
        neighbours = min(safety.max_neighbours, robots - 1) if safety.avoid_robots else 0
        obstacle_rows = min(MAX_OBSTACLES, obstacles) if safety.avoid_obstacles else 0
        rows = 4 * mpc.moves + checks * (neighbours + obstacle_rows)
        return cls(rows, 2 + (neighbours > 0) + (obstacle_rows > 0))


def qp_size(mpc: MPC, safety: SafetyRows | None = None) -> QPSize:
    """The size of each robot's QP under ``mpc`` (a valid ``scenario.models.MPC``), with the
    safety rows ``safety`` (none when None)."""
    N, Nu = mpc.horizon, mpc.moves
    limited = _limited(mpc.output_limits)
    slacks = limited if mpc.soft_output_limits is not None else 0
    n = 2 * Nu + slacks
    p = 0
    p += 2 * Nu if _limited(mpc.torque_limits) else 0
    p += 2 * Nu if _limited(mpc.torque_increment_limits) else 0
    if slacks:  # one-sided rows: one per finite side and step, then s >= 0
        sides = sum(v is not None for v in [*mpc.output_limits.min, *mpc.output_limits.max])
        p += sides * N + slacks
    elif limited:
        p += 3 * N
    if safety is not None:
        n += safety.slacks
        p += safety.rows + safety.slacks
    active = min(p, n)
    memory = 8.0 * (3 * N * 2 * Nu + n * n + 2 * p * n + 2 * p * p)
    flop = (
        2.0 * 3 * N * (2 * Nu) ** 2  # Phi' Q Phi
        + n**3 / 3  # Cholesky of W
        + 2.0 * p * n * n  # B = L^-1 E'
        + 2.0 * n * p * p  # M = B' B
        + ITERATIONS * (6.0 * p * p + active**3 / 3)  # network steps
    )
    return QPSize(n, p, memory, flop)


def size_issues(mpc: MPC, robots: int, safety: SafetyRows | None = None) -> list[Issue]:
    """QPs whose memory, or whose work for one step of every robot, is beyond the limits
    (with the safety rows ``safety``)."""
    size = qp_size(mpc, safety)
    step_flop = size.flop * robots * mpc.sqp_iterations
    qps = "" if mpc.sqp_iterations == 1 else f", {mpc.sqp_iterations} QPs each"
    cost = (
        f"N = {mpc.horizon:,} and Nu = {mpc.moves:,} give each robot's QP "
        f"{size.variables:,} variables and {size.rows:,} rows: about {_bytes(size.bytes)} of "
        f"memory per QP, and about {step_flop:.2g} floating-point operations for a step of the "
        f"{counted(robots, 'robot')}{qps} ({_seconds(step_flop / FLOP_RATE)} at "
        f"{FLOP_RATE / 1e9:g} GFLOP/s)"
    )
    if size.bytes > MAX_QP_BYTES:
        limit = f"at most {_bytes(MAX_QP_BYTES)} per QP"
    elif step_flop > MAX_STEP_FLOP:
        limit = f"at most {MAX_STEP_FLOP:.2g} operations per step"
    else:
        return []
    return [
        (
            ("mpc",),
            f"the problem is too large to run: {cost}; {limit}. Reduce mpc.horizon or "
            "mpc.control_horizon (or the number of robots)",
        )
    ]


#: The robot's constants that enter its model, with their units (``scenario.models.Robot``).
_CONSTANTS = {"mass": "kg", "wheel_radius": "m", "half_axle": "m", "inertia": "kg·m²"}


def conditioning_issues(
    robots: list[Robot], mpc: MPC, dt: float, safety: SafetyRows | None = None
) -> list[Issue]:
    """Robots whose first QP's Hessian is numerically singular (one issue for them all).

    Builds each robot's first prediction (its initial state and torques, the plan at zero);
    robots of equal parameters and start share one computation. Call it only when
    :func:`size_issues` finds nothing. The issue is located at the robot's constant that
    causes it, when putting that constant back to its default makes the QP well conditioned
    (``mass: 1e-12``), else at ``mpc.horizon``.
    """
    settings = mpc.settings()
    seen: dict[Any, float] = {}

    def condition(robot: Robot) -> float:
        start = robot.initial_state
        # W does not depend on the position: robots that differ only there share it
        key = (robot.params(), start.heading_deg, start.speed, start.omega, robot.initial_torque)
        if key not in seen:
            seen[key] = _first_condition(robot, mpc, settings, dt, safety)
        return seen[key]

    bad = [
        (index, robot)
        for index, robot in enumerate(robots)
        if not condition(robot) <= MAX_CONDITION
    ]
    if not bad:
        return []
    index, robot = bad[0]
    measured = condition(robot)
    measured_text = f"{measured:.2g}" if np.isfinite(measured) else "beyond double precision"
    others = f" (and {counted(len(bad) - 1, 'more robot', 'more robots')})" if len(bad) > 1 else ""
    singular = (
        f"the first QP of robot '{robot.name}'{others} is numerically singular: its Hessian's "
        f"condition number is {measured_text}, above {MAX_CONDITION:.0e}, so no solver can "
        "answer it"
    )
    culprits = _culprit_constants(robot, condition)
    if culprits:
        fields = type(robot).model_fields
        values = " and ".join(
            f"{name} {getattr(robot, name):g} {_CONSTANTS[name]}" for name in culprits
        )
        defaults = " and ".join(
            f"{name} {fields[name].default:g} {_CONSTANTS[name]}" for name in culprits
        )
        verb = "is" if len(culprits) == 1 else "are"
        return [
            (
                ("robots", index, culprits[0]),
                f"{singular}: its {values} {verb} too extreme for this model (with the "
                f"default {defaults} the QP is well conditioned); check the robot's "
                f"{' and '.join(culprits)}",
            )
        ]
    return [
        (
            ("mpc", "horizon"),
            f"{singular}: a prediction of N dt = {mpc.horizon * dt:g} s is too long, or the "
            "robot's mass, wheel_radius, half_axle or inertia too extreme, for these weights; "
            "shorten mpc.horizon, check the robot, or raise mpc.R",
        )
    ]


def conditioning_warnings(
    robots: list[Robot], mpc: MPC, dt: float, safety: SafetyRows | None = None
) -> list[Issue]:
    """Doubtful, not wrong: robots whose first QP's Hessian has a condition number above
    :data:`~formcli.scenario.limits.WARN_CONDITION` (but within :data:`MAX_CONDITION`, else
    :func:`conditioning_issues` refuses it), located at ``mpc.horizon``; with the safety
    slacks of ``safety``."""
    settings = mpc.settings()
    seen: dict[Any, float] = {}
    worst, name = 0.0, ""
    for robot in robots:
        start = robot.initial_state
        key = (robot.params(), start.heading_deg, start.speed, start.omega, robot.initial_torque)
        if key not in seen:
            seen[key] = _first_condition(robot, mpc, settings, dt, safety)
        if seen[key] > worst:
            worst, name = seen[key], robot.name
    if not WARN_CONDITION < worst <= MAX_CONDITION:
        return []
    return [
        (
            ("mpc", "horizon"),
            f"makes the QP ill-conditioned: the first QP Hessian of robot '{name}' has a condition "
            f"number of {worst:.2g} (above {WARN_CONDITION:.0e}), so the solvers' answers lose "
            f"digits and may not converge; a prediction of N dt = {mpc.horizon * dt:g} s is "
            "long for these weights: shorten mpc.horizon or raise mpc.R",
        )
    ]


def _first_condition(
    robot: Robot, mpc: MPC, settings: Any, dt: float, safety: SafetyRows | None
) -> float:
    """The condition number of ``robot``'s first QP Hessian (inf when not usable), with the
    safety slacks' columns of ``safety``: ``W`` is block diagonal in them (each adds the
    eigenvalue ``2 SLACK_QUADRATIC``)."""
    from formcli.model.mpc import predict  # numba-compiled rollout: imported when needed

    state = robot.initial_state.vector()
    torque = np.asarray(robot.initial_torque, dtype=float)
    reference = np.tile(state[:3], (mpc.horizon + 1, 1))  # the start pose, held
    zeros = np.zeros(2 * mpc.moves)
    with np.errstate(all="ignore"):
        try:
            qp = predict(robot.params(), settings, dt, state, torque, zeros, reference).qp
        except (ValueError, ArithmeticError):  # entries overflow (mass 1e-300 kg...)
            return float("inf")
    if safety is None or not safety.slacks:
        return _condition(qp.W)
    from formcli.model.avoidance import SLACK_QUADRATIC

    return _condition(qp.W, 2.0 * SLACK_QUADRATIC)


def _culprit_constants(robot: Robot, condition: Any) -> list[str]:
    """The constants of ``robot`` (set away from their defaults) that make its first QP
    singular: the one whose default alone makes it well conditioned, else all of them if
    their defaults together do; [] when the robot's constants are not the cause."""
    fields = type(robot).model_fields
    changed = [name for name in _CONSTANTS if getattr(robot, name) != fields[name].default]
    if not changed:
        return []
    for name in changed:
        if condition(robot.model_copy(update={name: fields[name].default})) <= MAX_CONDITION:
            return [name]
    defaults = {name: fields[name].default for name in changed}
    return changed if condition(robot.model_copy(update=defaults)) <= MAX_CONDITION else []


def _condition(W: np.ndarray, *more: float) -> float:
    """The condition number of the symmetric ``W`` with the diagonal entries ``more`` in a
    block of their own (inf when it is not positive definite or not finite)."""
    if not np.all(np.isfinite(W)):
        return float("inf")
    eigenvalues = np.linalg.eigvalsh(0.5 * (W + W.T))
    lowest = min((float(eigenvalues[0]), *more))
    highest = max((float(eigenvalues[-1]), *more))
    return highest / lowest if lowest > 0 else float("inf")


def _limited(limits: Any) -> int:
    """How many of ``limits``' values are limited on either side."""
    pairs = zip(limits.min, limits.max, strict=False)
    return sum(lo is not None or hi is not None for lo, hi in pairs)


def _bytes(value: float) -> str:
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if value >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value:.0f} B"


def _seconds(value: float) -> str:
    for unit, scale in (("years", 3.156e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if value >= scale:
            return f"about {value / scale:.2g} {unit}"
    return f"about {value:.2g} s"
