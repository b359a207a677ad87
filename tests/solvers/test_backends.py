"""The reference backends: row conversion, multiplier signs, accuracy, statuses, set-up reuse.

Every test runs on every reference backend installed here (the SDN where it makes sense too),
against a QP whose solution is known in closed form and against OSQP at 1e-10 on the
generated QPs of ``qp_cases``.
"""

from __future__ import annotations

import numpy as np
import pytest
from formcli.solvers import QP, Result, dual_residual, get_solver, primal_residual
from formcli.solvers.convert import Rows, inequality_form, multipliers_from_z, z_from_multipliers
from formcli.solvers.reference import ReferenceSolver, audit
from formcli.solvers.registry import SolverUnavailable, registered_solvers
from qp_cases import generated_set, random_qp

REFERENCES = ["osqp", "proxsuite", "cvxpy", "daqp", "clarabel", "highs", "scs", "piqp", "quadprog"]


def _installed(names: list[str]) -> list:
    params = []
    for name in names:
        try:
            registered_solvers()[name].load()
            params.append(name)
        except SolverUnavailable:
            params.append(pytest.param(name, marks=pytest.mark.skip(f"{name} not installed")))
    return params


BACKENDS = _installed(REFERENCES)
WITH_SDN = ["sdn", *BACKENDS]

# One QP with every kind of row, solution known by hand (W = I):
#   row 0: -1 <= x0 <= 1 with c0 = -3   -> x0 = 1 at its upper bound, z0 = -2
#   row 1: x1 >= 1 (h = inf)            -> x1 = 1 at its lower bound, z1 = +1
#   row 2: x2 <= -1 (l = -inf)          -> x2 = -1 at its upper bound, z2 = -1
#   row 3: free (-inf, inf)             -> z3 = 0
#   row 4: x3 + x4 == 1 (equality)      -> x3 = x4 = 1/2, z4 = 1/2
#   row 5: -10 <= x0 + x1 <= 10         -> inactive, z5 = 0
KNOWN = QP(
    W=np.eye(5),
    c=np.array([-3.0, 0.0, 0.0, 0.0, 0.0]),
    E=np.array(
        [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
            [1.0, 1.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0, 1.0],
            [1.0, 1.0, 0.0, 0.0, 0.0],
        ]
    ),
    l=[-1.0, 1.0, -np.inf, -np.inf, 1.0, -10.0],
    h=[1.0, np.inf, -1.0, np.inf, 1.0, 10.0],
)
KNOWN_X = np.array([1.0, 1.0, -1.0, 0.5, 0.5])
KNOWN_Z = np.array([-2.0, 1.0, -1.0, 0.0, 0.5, 0.0])

CASES = generated_set()
SOME = CASES[::3]  # every shape and conditioning, one QP of each


@pytest.fixture(scope="module")
def reference() -> dict[str, Result]:
    osqp = get_solver("osqp", eps_abs=1e-10, eps_rel=1e-10)
    return {name: osqp.solve(qp) for name, qp in CASES}


def _scale(a: np.ndarray) -> float:
    return max(1.0, float(np.max(np.abs(a))))


# --- the conversion itself -------------------------------------------------------------------


def test_rows_split_equalities_one_sided_two_sided_and_free_rows():
    rows = Rows.of(KNOWN)
    np.testing.assert_array_equal(rows.eq, [4])
    np.testing.assert_array_equal(rows.upper, [0, 2, 5])
    np.testing.assert_array_equal(rows.lower, [0, 1, 5])
    G, g, A, b = inequality_form(KNOWN, rows)
    np.testing.assert_array_equal(G, np.vstack((KNOWN.E[[0, 2, 5]], -KNOWN.E[[0, 1, 5]])))
    np.testing.assert_array_equal(g, [1.0, -1.0, 10.0, 1.0, -1.0, 10.0])
    np.testing.assert_array_equal(A, KNOWN.E[[4]])
    np.testing.assert_array_equal(b, [1.0])
    assert np.all(G @ KNOWN_X <= g + 1e-12) and np.allclose(A @ KNOWN_X, b)


def test_multipliers_map_back_and_forth():
    rows = Rows.of(KNOWN)
    u, y = multipliers_from_z(rows, KNOWN_Z)
    assert np.all(u >= 0)
    # W x + c + G'u + A'y = 0  <=>  W x + c = E'z
    G, _, A, _ = inequality_form(KNOWN, rows)
    np.testing.assert_allclose(KNOWN_X + KNOWN.c + G.T @ u + A.T @ y, 0.0, atol=1e-15)
    np.testing.assert_allclose(z_from_multipliers(rows, u, y), KNOWN_Z)
    assert dual_residual(KNOWN, KNOWN_X, KNOWN_Z) == 0.0


def test_only_infinite_bounds_give_no_constraints():
    qp = QP(W=np.eye(2), c=[1.0, -1.0], E=np.eye(2), l=[-np.inf] * 2, h=[np.inf] * 2)
    rows = Rows.of(qp)
    assert rows.m_ineq == 0 and rows.eq.size == 0
    assert inequality_form(qp, rows) == (None, None, None, None)


# --- every backend on the hand-made QP -------------------------------------------------------


@pytest.mark.parametrize("name", WITH_SDN)
def test_known_solution_and_multiplier_signs(name):
    r = get_solver(name).solve(KNOWN)
    assert r.converged and r.status == "solved", (r.status, r.info)
    np.testing.assert_allclose(r.x, KNOWN_X, atol=1e-7)
    np.testing.assert_allclose(r.z, KNOWN_Z, atol=1e-6)
    assert r.z[1] > 0  # at a lower bound
    assert r.z[0] < 0 and r.z[2] < 0  # at an upper bound
    assert r.solve_time > 0
    assert isinstance(r.iterations, int)
    assert r.iterations > 0 or not type(get_solver(name)).iterations_reported


@pytest.mark.parametrize("name", BACKENDS)
def test_result_fields_of_a_reference_backend(name):
    solver = get_solver(name)
    assert isinstance(solver, ReferenceSolver)
    r = solver.solve(KNOWN)
    info = r.info
    assert {"primal_residual", "dual_residual", "duality_gap", "backend_status"} <= set(info)
    assert r.residual == max(info["primal_residual"], info["dual_residual"])
    assert info["primal_residual"] == primal_residual(KNOWN, r.x)
    assert info["iterations_reported"] is type(solver).iterations_reported
    if not info["iterations_reported"]:
        assert r.iterations == 0


# --- generated QPs: ill-conditioned, infinite bounds, equality rows --------------------------


@pytest.mark.parametrize("name", BACKENDS)
def test_generated_qps_match_osqp_and_the_sdn(name, reference):
    solver = get_solver(name)
    sdn = get_solver("sdn")
    for case, qp in SOME:
        r = solver.solve(qp)
        ref = reference[case]
        assert r.converged, (case, r.status, r.info)
        assert np.max(np.abs(r.x - ref.x)) <= 1e-6 * _scale(ref.x), case
        assert np.max(np.abs(r.z - ref.z)) <= 1e-5 * _scale(ref.z), case
        s = sdn.solve(qp)
        assert np.max(np.abs(r.x - s.x)) <= 1e-6 * _scale(s.x), case
        # signs: z >= 0 only where the lower bound is active, <= 0 only at the upper one
        Ex = qp.E @ r.x
        tol = 1e-6 * _scale(r.z)
        at_lower = np.isclose(Ex, qp.l, atol=1e-6)
        at_upper = np.isclose(Ex, qp.h, atol=1e-6)
        assert np.all((r.z <= tol) | at_lower), case
        assert np.all((r.z >= -tol) | at_upper), case


@pytest.mark.parametrize("name", [n for n in BACKENDS if n in ("osqp", "proxsuite", "scs", "daqp")])
def test_warm_started_sequence_matches_cold_solves(name):
    # a sequence like the MPC loop's: same rows, drifting cost, warm start from the last answer
    rng = np.random.default_rng(3)
    base = random_qp(rng, n=6, p=12, condition=1e3, equality_rows=2)
    warm = get_solver(name)
    assert warm.supports_warm_start
    last = None
    for k in range(5):
        qp = QP(W=base.W, c=base.c + 0.1 * k, E=base.E, l=base.l, h=base.h)
        r = warm.solve(qp, warm_start=last)
        cold = get_solver("osqp", eps_abs=1e-10, eps_rel=1e-10).solve(qp)
        assert r.converged, (k, r.status)
        assert np.max(np.abs(r.x - cold.x)) <= 1e-6 * _scale(cold.x)
        last = r


# --- statuses: infeasible, not convex, inaccurate --------------------------------------------


@pytest.mark.parametrize("name", BACKENDS)
def test_contradicting_equality_rows_are_not_solved(name):
    E = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    qp = QP(W=np.eye(3), c=np.ones(3), E=E, l=[1.0, 2.0, -1.0], h=[1.0, 2.0, 1.0])
    r = get_solver(name).solve(qp)
    assert not r.converged and r.status != "solved"


def test_cvxpy_reports_a_singular_hessian():
    qp = QP(W=np.zeros((2, 2)), c=[1.0, 1.0], E=np.eye(2), l=[0.0, 0.0], h=[1.0, 1.0])
    r = get_solver("cvxpy").solve(qp)
    assert not r.converged and r.status == "not_strictly_convex"


def test_audit_catches_a_wrong_answer():
    # a backend that says "found" for a point that is not optimal gets "inaccurate"
    class Liar(ReferenceSolver):
        name = "liar"

        def _solve(self, qp, warm_start):
            return Result(np.zeros(qp.n), np.zeros(qp.p), True, "solved", 1, 0.0, 0.0, {})

    r = Liar().solve(KNOWN)
    assert not r.converged and r.status == "inaccurate"
    assert r.info["dual_residual"] > 1.0
    primal, dual, gap, passed = audit(KNOWN, KNOWN_X, KNOWN_Z, 1e-12)
    assert passed and primal == dual == 0.0 and gap < 1e-12


# --- set-up reuse ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n in BACKENDS if n in ("osqp", "proxsuite", "cvxpy")])
def test_set_up_is_kept_for_the_same_row_split(name):
    solver = get_solver(name)
    solver.solve(KNOWN)
    kept = solver.__dict__.get("_solver") or solver.__dict__.get("_model")
    moved = QP(W=2 * np.eye(5), c=KNOWN.c + 0.5, E=KNOWN.E, l=KNOWN.l, h=KNOWN.h)
    r = solver.solve(moved)
    assert r.converged
    assert (solver.__dict__.get("_solver") or solver.__dict__.get("_model")) is kept
    np.testing.assert_allclose(r.x, get_solver("sdn").solve(moved).x, atol=1e-7)
    E = KNOWN.E.copy()
    E[5, 2] = 1.0  # another zero pattern and another row split
    other = QP(W=np.eye(5), c=KNOWN.c, E=E, l=KNOWN.l, h=np.full(6, np.inf))
    result = solver.solve(other)
    assert result.converged
    np.testing.assert_allclose(result.x, get_solver("sdn").solve(other).x, atol=1e-7)
    current = solver.__dict__.get("_solver") or solver.__dict__.get("_model")
    if name == "osqp":  # set up on the dense pattern: new zeros are still an update
        assert current is kept
        fewer = QP(W=np.eye(5), c=KNOWN.c, E=E[:4], l=KNOWN.l[:4], h=KNOWN.h[:4])
        assert solver.solve(fewer).converged
        current = solver.__dict__.get("_solver")  # another shape needs a new set-up
    assert current is not kept


@pytest.mark.parametrize("name", BACKENDS)
def test_a_qp_without_rows(name):
    """No constraint rows at all (p = 0): the unconstrained optimum -W^-1 c."""
    W = np.array([[4.0, 1.0], [1.0, 3.0]])
    qp = QP(W=W, c=np.array([1.0, -2.0]), E=np.zeros((0, 2)), l=np.zeros(0), h=np.zeros(0))
    r = get_solver(name).solve(qp)
    assert r.converged and r.z.shape == (0,)
    np.testing.assert_allclose(r.x, -np.linalg.solve(W, qp.c), atol=1e-7)
