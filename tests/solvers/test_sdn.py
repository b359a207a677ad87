"""The SDN solver against OSQP at 1e-10 on the generated QPs, its residual and its statuses."""

from __future__ import annotations

import numpy as np
import pytest
from formcli.solvers import QP, dual_residual, get_solver, primal_residual
from qp_cases import generated_set, hard_set, random_qp

CASES = generated_set()
CHEAP = [(name, qp) for name, qp in CASES if name.startswith(("cond1e+00-n4", "cond1e+02-n4"))]


@pytest.fixture(scope="module")
def reference():
    osqp = get_solver("osqp", eps_abs=1e-10, eps_rel=1e-10)
    return {name: osqp.solve(qp) for name, qp in CASES}


def _residual(qp: QP, x: np.ndarray, z: np.ndarray) -> float:
    Ev = qp.E @ x
    return float(np.max(np.abs(Ev - np.clip(Ev - z, qp.l, qp.h)), initial=0.0))


def _same_residual(qp, r):
    # independent recomputation; only the summation order of E @ x differs
    scale = max(1.0, float(np.max(np.abs(qp.E @ r.x), initial=0.0)))
    assert abs(r.residual - _residual(qp, r.x, r.z)) <= 1e-13 * scale


def _close(x, x_ref, rel=1e-5) -> bool:
    return float(np.max(np.abs(x - x_ref))) <= rel * max(1.0, float(np.max(np.abs(x_ref))))


def _check(qp, r, ref):
    assert r.converged and r.status == "solved"
    assert _close(r.x, ref.x), np.max(np.abs(r.x - ref.x))
    _same_residual(qp, r)
    assert r.residual <= r.info["tolerance"]
    assert set(r.info) >= {"method", "tolerance", "primal_residual", "dual_residual"}
    assert r.info["dual_residual"] <= 1e-6 * max(1.0, float(np.max(np.abs(qp.c))))


@pytest.mark.parametrize("name, qp", CASES, ids=[n for n, _ in CASES])
def test_implicit_matches_osqp(name, qp, reference):
    ref = reference[name]
    r = get_solver("sdn").solve(qp)
    _check(qp, r, ref)
    # multipliers: unique here (active rows are independent), SDN z == -OSQP y
    assert _close(r.z, ref.z, rel=1e-4)


@pytest.mark.parametrize("name, qp", CHEAP, ids=[n for n, _ in CHEAP])
def test_euler_matches_osqp_on_cheap_cases(name, qp, reference):
    r = get_solver("sdn", method="euler", max_iter=400_000).solve(qp)
    _check(qp, r, reference[name])


def test_euler_with_few_steps_is_not_solved():
    _, qp = CASES[-1]  # cond 1e6
    r = get_solver("sdn", method="euler", max_iter=50).solve(qp)
    assert not r.converged and r.status != "solved"
    assert r.residual > r.info["tolerance"]
    _same_residual(qp, r)


def test_implicit_with_one_step_is_not_solved():
    _, qp = CASES[-1]
    r = get_solver("sdn", max_iter=1).solve(qp)
    assert not r.converged and r.status == "max_iter" and r.iterations == 1
    assert r.residual > r.info["tolerance"]


def r_limit(method: str) -> int:
    """The SDN's default iteration limit for ``method``."""
    return get_solver("sdn", method=method).max_iter


@pytest.mark.parametrize("method", ["implicit", "euler"])
def test_contradicting_equality_rows(method):
    E = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    qp = QP(W=np.eye(3), c=np.ones(3), E=E, l=[1.0, 2.0, -1.0], h=[1.0, 2.0, 1.0])
    r = get_solver("sdn", method=method, max_iter=None if method == "implicit" else 2000).solve(qp)
    assert not r.converged and r.status != "solved"
    assert r.residual > r.info["tolerance"]
    if method == "implicit":  # detected, not run to the iteration limit
        assert r.status == "primal_infeasible" and r.iterations < r_limit("implicit")


@pytest.mark.parametrize("seed", range(3))
def test_empty_box(seed):
    rng = np.random.default_rng(seed)
    qp0 = random_qp(rng, n=5, p=8, condition=1e3)
    # x1 + x2 >= 1, x1 <= 0, x2 <= 0 cannot hold together
    E = np.vstack([qp0.E, [[1, 1, 0, 0, 0], [1, 0, 0, 0, 0], [0, 1, 0, 0, 0]]])
    l = np.concatenate([qp0.l, [1.0, -np.inf, -np.inf]])
    h = np.concatenate([qp0.h, [np.inf, 0.0, 0.0]])
    qp = QP(W=qp0.W, c=qp0.c, E=E, l=l, h=h)
    r = get_solver("sdn").solve(qp)
    assert not r.converged and r.status != "solved"
    assert r.residual > r.info["tolerance"]
    assert r.status == "primal_infeasible" or r.iterations == r_limit("implicit")


@pytest.mark.parametrize("name, qp", CASES[::5], ids=[n for n, _ in CASES[::5]])
def test_warm_start_from_solution(name, qp):
    sdn = get_solver("sdn")
    r = sdn.solve(qp)
    again = sdn.solve(qp, warm_start=r)
    assert again.converged and again.iterations <= 2
    assert _close(again.x, r.x, rel=1e-8)


def test_warm_start_after_small_change():
    rng = np.random.default_rng(7)
    sdn = get_solver("sdn")
    for _, qp in CASES[::4]:
        r = sdn.solve(qp)
        qp2 = QP(W=qp.W, c=qp.c * (1 + 1e-3 * rng.standard_normal(qp.n)), E=qp.E, l=qp.l, h=qp.h)
        warm, cold = sdn.solve(qp2, warm_start=r), sdn.solve(qp2)
        assert warm.converged and cold.converged
        assert warm.iterations <= cold.iterations
        assert _close(warm.x, cold.x, rel=1e-7)


@pytest.mark.parametrize("method", ["implicit", "euler"])
def test_no_constraints(method):
    W = np.array([[4.0, 1.0], [1.0, 3.0]])
    c = np.array([1.0, -2.0])
    qp = QP(W=W, c=c, E=np.zeros((0, 2)), l=np.zeros(0), h=np.zeros(0))
    r = get_solver("sdn", method=method).solve(qp)
    assert r.converged and r.z.shape == (0,)
    np.testing.assert_allclose(r.x, np.linalg.solve(W, -c), rtol=1e-12)


@pytest.mark.parametrize("method", ["implicit", "euler"])
def test_only_infinite_bounds(method):
    W = np.diag([1.0, 10.0])
    c = np.array([1.0, 1.0])
    qp = QP(W=W, c=c, E=np.eye(2), l=[-np.inf, -np.inf], h=[np.inf, np.inf])
    r = get_solver("sdn", method=method).solve(qp)
    assert r.converged
    np.testing.assert_allclose(r.x, [-1.0, -0.1], rtol=1e-9)
    np.testing.assert_array_equal(r.z, 0.0)


def test_equality_rows_and_sign_convention():
    # min 1/2 |x|^2 - x1 - x2 + x3  s.t.  x1 + x2 + x3 = 1,  x1 <= 0.2 (upper active),
    # x3 >= 0.1 (lower active), -5 <= x2 <= 5 (inactive)
    E = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    qp = QP(
        W=np.eye(3), c=[-1.0, -1.0, 1.0], E=E, l=[1.0, -np.inf, 0.1, -5.0], h=[1.0, 0.2, np.inf, 5]
    )
    r = get_solver("sdn").solve(qp)
    assert r.converged
    np.testing.assert_allclose(r.x, [0.2, 0.7, 0.1], atol=1e-9)
    np.testing.assert_allclose(qp.W @ r.x + qp.c, qp.E.T @ r.z, atol=1e-9)  # W v + c = E'z
    assert r.z[1] < 0  # upper bound active
    assert r.z[2] > 0  # lower bound active
    assert r.z[3] == pytest.approx(0.0, abs=1e-12)  # inactive
    ref = get_solver("osqp", eps_abs=1e-10, eps_rel=1e-10).solve(qp)
    np.testing.assert_allclose(r.z, ref.z, atol=1e-6)


def test_not_strictly_convex():
    qp = QP(W=np.diag([1.0, -1.0]), c=np.zeros(2), E=np.eye(2), l=-np.ones(2), h=np.ones(2))
    for method in ("implicit", "euler"):
        r = get_solver("sdn", method=method).solve(qp)
        assert not r.converged and r.status == "not_strictly_convex"


def test_unknown_method():
    with pytest.raises(ValueError):
        get_solver("sdn", method="rk4")


def test_solve_batch_equals_solving_one_by_one():
    rng = np.random.default_rng(7)
    qps = [random_qp(rng, n=6, p=12, condition=1e4, equality_rows=1) for _ in range(8)]
    solver = get_solver("sdn")
    single = [solver.solve(qp) for qp in qps]
    warm = [solver.solve(qp, r) for qp, r in zip(qps, single, strict=True)]
    batch = solver.solve_batch(qps)
    batch_warm = solver.solve_batch(qps, single)
    for a, b in zip(single + warm, batch + batch_warm, strict=True):
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.z, b.z)
        assert (a.status, a.iterations, a.converged) == (b.status, b.iterations, b.converged)
        assert a.residual == b.residual


def test_solve_stacked_holds_its_results_as_arrays_and_makes_each_when_read():
    """``solve_stacked`` returns a ``ResultBatch``: its arrays are the results' fields (a
    QP stopped at max_iter among them says so in both), each ``Result`` made once; a
    batch with some results replaced holds theirs, in its arrays too."""
    from dataclasses import replace

    from formcli.solvers import ResultBatch

    rng = np.random.default_rng(11)
    qps = [random_qp(rng, n=6, p=12, condition=1e4, equality_rows=1) for _ in range(6)]
    # (these take 14-17 iterations; with every row far from its bounds, 0 or 1)
    far = QP(W=qps[3].W, c=qps[3].c, E=qps[3].E, l=np.full(12, -1e6), h=np.full(12, 1e6))
    qps[3] = far
    solver = get_solver("sdn", max_iter=5)  # (the others stop early)
    W, c, E, l, h = (np.stack([getattr(q, f) for q in qps]) for f in ("W", "c", "E", "l", "h"))
    batch = solver.solve_stacked(W, c, E, l, h, np.zeros((6, 12)))
    assert isinstance(batch, ResultBatch) and len(batch) == 6
    one_by_one = [solver.solve(qp) for qp in qps]
    assert [r.converged for r in one_by_one] == [False, False, False, True, False, False]
    assert not batch.all_converged
    for i, (item, single) in enumerate(zip(batch, one_by_one, strict=True)):
        assert item is batch[i]
        assert (item.status, item.converged, item.iterations) == (
            single.status,
            single.converged,
            single.iterations,
        )
        assert batch.converged[i] == single.converged
        np.testing.assert_array_equal(item.x, single.x)
        if item.converged:
            np.testing.assert_array_equal(batch.x[i], item.x)
            np.testing.assert_array_equal(batch.z[i], item.z)
            assert (batch.iterations[i], batch.residual[i]) == (item.iterations, item.residual)
        assert batch.solve_time[i] == item.solve_time > 0
    again = get_solver("sdn").solve(qps[1])
    assert again.converged
    swapped = batch.replaced({1: replace(again, iterations=99)})
    assert swapped[1].iterations == swapped.iterations[1] == 99
    np.testing.assert_array_equal(swapped.x[1], again.x)
    assert swapped[0] is batch[0] and swapped.converged[1] and batch.iterations[1] != 99
    assert [r.status for r in batch + swapped][6 + 1] == "solved"


def test_solve_batch_with_mixed_shapes_falls_back_to_single_solves():
    rng = np.random.default_rng(8)
    qps = [random_qp(rng, n=4, p=6), random_qp(rng, n=5, p=7)]
    results = get_solver("sdn").solve_batch(qps)
    assert [r.x.shape for r in results] == [(4,), (5,)]
    assert all(r.converged for r in results)


@pytest.mark.parametrize("name, qp", CASES, ids=[n for n, _ in CASES])
def test_euler_is_right_or_says_it_is_not(name, qp, reference):
    """On every generated QP the plain simulation either reaches the optimum (and says
    "solved") or stops at max_iter with a residual above its tolerance: never a
    half-converged answer reported as solved."""
    r = get_solver("sdn", method="euler", max_iter=3_000).solve(qp)
    _same_residual(qp, r)
    if r.converged:
        _check(qp, r, reference[name])
    else:
        assert r.status == "max_iter" and r.iterations == 3_000
        assert r.residual > r.info["tolerance"]


@pytest.mark.parametrize(
    "options", [{"atol": -1.0}, {"rtol": float("nan")}, {"max_iter": -1}, {"dt0": 0.0}]
)
def test_bad_options_are_rejected_when_made(options):
    # scenario checks rely on it: they make the SDN but do not solve a probe QP with it
    assert get_solver("sdn").checks_options_when_made
    with pytest.raises(ValueError, match=next(iter(options))):
        get_solver("sdn", **options)


def test_every_bad_option_is_reported_at_once():
    with pytest.raises(ValueError) as info:
        get_solver("sdn", method="rk4", atol=-1, max_iter=2.5)
    assert str(info.value) == (
        "unknown SDN method 'rk4' (choose one of implicit, euler); atol must be a finite "
        "number >= 0 (found -1); max_iter must be a whole number (found 2.5)"
    )
    with pytest.raises(TypeError, match=r"^atol must be a number .*; dt0 must be a number"):
        get_solver("sdn", atol="x", dt0=True)  # type errors only: still a TypeError


def test_options_found_good_once_are_taken_again_but_their_lookalikes_are_checked():
    """A fleet's solvers share their options, checked once (``_CHECKED_OPTIONS``); a value
    equal to a good one but of another type (``True`` for 1, ``1.0`` for 1) is checked as
    itself."""
    get_solver("sdn", max_iter=1, atol=1e-6)
    get_solver("sdn", max_iter=1, atol=1e-6)  # (taken from the checked ones)
    with pytest.raises(TypeError, match="max_iter must be a whole number"):
        get_solver("sdn", max_iter=True, atol=1e-6)
    with pytest.raises(TypeError, match="max_iter must be a whole number"):
        get_solver("sdn", max_iter=1.0, atol=1e-6)
    with pytest.raises(ValueError, match="max_iter must be at least 1"):
        get_solver("sdn", max_iter=np.int64(0), atol=1e-6)


HARD = hard_set(30)


@pytest.mark.parametrize("name, qp", HARD, ids=[n for n, _ in HARD])
def test_hard_qps_converge_within_the_iteration_limit(name, qp):
    """8-40 variables, up to 120 rows, equality rows, infinite bounds, cond(W) up to 1e6:
    every one solved to 1e-6 (primal and dual residual), the same x as DAQP's."""
    r = get_solver("sdn").solve(qp)
    assert r.converged and r.status == "solved", (r.status, r.iterations, r.residual)
    assert r.iterations < r_limit("implicit")
    assert primal_residual(qp, r.x) <= 1e-6
    assert dual_residual(qp, r.x, r.z) <= 1e-6
    _same_residual(qp, r)
    ref = get_solver("daqp").solve(qp)
    assert ref.converged
    assert _close(r.x, ref.x, rel=1e-5), np.max(np.abs(r.x - ref.x))


# ---------------------------------------------------------------- the start and the trial step


def test_a_right_warm_start_is_returned_at_once():
    """The start itself passes the verdict: 0 iterations, its multipliers as they were."""
    sdn = get_solver("sdn")
    for _, qp in CASES[::7]:
        r = sdn.solve(qp)
        again = sdn.solve(qp, warm_start=r)
        assert again.converged and again.status == "solved" and again.iterations == 0
        np.testing.assert_array_equal(again.z, r.z)
        _same_residual(qp, again)


def test_the_trial_step_lands_on_the_optimum_of_one_active_row():
    # min 1/2 |x - (2, 0)|^2  s.t.  x1 <= 1: the free optimum breaks the row, the trial step
    # on that row is the optimum (z <= 0 at an upper bound)
    qp = QP(W=np.eye(2), c=np.array([-2.0, 0.0]), E=np.array([[1.0, 0.0]]), l=[-np.inf], h=[1.0])
    r = get_solver("sdn").solve(qp)
    assert r.converged and r.status == "solved" and r.iterations == 1
    np.testing.assert_allclose(r.x, [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(r.z, [-1.0], atol=1e-15)
    _same_residual(qp, r)


def test_a_wrong_trial_piece_is_forgotten_and_the_iterations_go_on():
    # min 1/2 |x - (2, 2)|^2  s.t.  x1 + x2 <= 2, x1 <= 1.5: the free optimum breaks both
    # rows, but only the first is active at the optimum (1, 1); the trial step on both rows
    # gives the second a multiplier of the wrong sign, which the verdict refuses
    E = np.array([[1.0, 1.0], [1.0, 0.0]])
    qp = QP(W=np.eye(2), c=np.array([-2.0, -2.0]), E=E, l=[-np.inf, -np.inf], h=[2.0, 1.5])
    r = get_solver("sdn").solve(qp)
    assert r.converged and r.status == "solved" and r.iterations > 1
    np.testing.assert_allclose(r.x, [1.0, 1.0], atol=1e-8)
    np.testing.assert_allclose(r.z, [-1.0, 0.0], atol=1e-8)
    _same_residual(qp, r)


def test_a_trusted_qp_is_solved_as_the_checked_one():
    """``QP.trusted`` has no packed block: the solve packs it, into the same compiled call."""
    sdn = get_solver("sdn")
    for _, qp in CASES[::6]:
        trusted = QP.trusted(qp.W.copy(), qp.c.copy(), qp.E.copy(), qp.l.copy(), qp.h.copy())
        a, b = sdn.solve(qp), sdn.solve(trusted)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.z, b.z)
        same = ("status", "iterations", "residual", "info")
        assert [getattr(a, f) for f in same] == [getattr(b, f) for f in same]


def test_a_warm_start_of_another_type_is_converted():
    sdn = get_solver("sdn")
    _, qp = CASES[3]
    r = sdn.solve(qp)
    listed = sdn.solve(qp, warm_start=type("Start", (), {"x": list(r.x), "z": list(r.z)})())
    strided = np.repeat(r.z, 2)[::2]  # not contiguous
    viewed = sdn.solve(qp, warm_start=type("Start", (), {"x": r.x, "z": strided})())
    for again in (listed, viewed):
        assert again.converged and again.iterations == 0
        np.testing.assert_array_equal(again.z, r.z)


def test_the_result_is_a_result_with_its_info_built_when_read():
    import dataclasses

    from formcli.solvers.problem import Result

    _, qp = CASES[2]
    r = get_solver("sdn").solve(qp)
    assert isinstance(r, Result)
    info = r.info
    assert info is r.info  # built once
    assert info["method"] == "implicit" and info["tolerance"] >= r.residual
    assert info["primal_residual"] == pytest.approx(primal_residual(qp, r.x), abs=1e-14)
    assert info["dual_residual"] == pytest.approx(dual_residual(qp, r.x, r.z), abs=1e-12)
    copy = dataclasses.replace(r, status="edited")
    assert copy.status == "edited" and copy.info == info and copy.iterations == r.iterations


def test_an_answer_that_overflowed_is_never_converged():
    """A warm start so large that ``E x`` overflows: the residual's threshold is infinite and
    the dual residual NaN; the verdict must not read that as within tolerance (a NaN dropped
    by ``max`` read as 0, and ``inf <= inf`` passed). The start is refused (not returned
    with 0 iterations); the active-set phase then finds the optimum, ``x = 0``, and that
    finite answer passes the verdict."""
    from types import SimpleNamespace

    qp = QP(W=np.eye(1), c=np.zeros(1), E=np.array([[2.0], [-2.0]]), l=-np.ones(2), h=np.ones(2))
    start = SimpleNamespace(x=np.zeros(1), z=np.array([1e308, 1e308]))
    for result in (
        get_solver("sdn").solve(qp, warm_start=start),
        get_solver("sdn").solve_batch([qp], [start])[0],
    ):
        assert result.iterations >= 1  # the overflowed start was not within tolerance
        assert result.converged and result.status == "solved"
        assert np.all(np.isfinite(result.x)) and np.all(np.isfinite(result.z))
        np.testing.assert_allclose(result.x, [0.0], atol=1e-12)
        _same_residual(qp, result)


def test_iterations_whose_own_test_passes_before_the_verdict_go_on_until_it_does():
    """A QP of a five-robot chain on a circle (one robot of mass 3 kg, inertia 0.5 kg m^2;
    cond(W) = 1.2e9), warm-started from the previous step's multipliers, as the closed loop
    solved it: the iterations' test in the scaled units passed at 13 iterations while the
    returned point's residual, 2.04e-9, was just above its threshold, 2.0e-9; the solve
    returned ``max_iter`` after 13 of 2000 iterations and the run aborted. They now go on
    with a tighter test of their own, and the answer passes the verdict."""
    from paths import ROOT

    case = np.load(ROOT / "tests" / "sdn_rounding_case.npz")
    qp = QP(W=case["W"], c=case["c"], E=case["E"], l=case["l"], h=case["h"])
    start = type("Start", (), {"x": np.zeros(qp.n), "z": case["z0"]})()
    sdn = get_solver("sdn")
    for result in (sdn.solve(qp, warm_start=start), sdn.solve_batch([qp], [start])[0]):
        assert result.converged and result.status == "solved", (result.status, result.residual)
        assert result.residual <= result.info["tolerance"]
        assert result.iterations < sdn.max_iter
        _same_residual(qp, result)


INCREMENT_LIMITS = """
name: inc-limits
robots:
  - {name: leader, initial_state: {speed: 1.0}, initial_torque: [0.5, -0.1]}
leader_reference: {type: circle, center: [0, 5], radius: 5}
mpc:
  torque_limits: {min: [-0.1, -0.1], max: [0.5, 0.5]}
  torque_increment_limits: {min: [-0.05, -0.05], max: [0.05, 0.05]}
simulation: {duration: 5}
"""


def test_ill_conditioned_loop_qps_are_solved_within_their_rounding_allowance(tmp_path):
    """A robot started against its torque-increment limits (cond(W) = 1.1e9): the iterations
    converged on their own E v, but the returned point's residual could not come below
    2.0e-9 (2.09e-9 after 853 iterations, 'stalled'; DAQP, quadprog and ProxSuite agree with
    its x to 2.1e-9) and the run aborted at step 0. Each such QP is now held to the threshold
    plus its rounding allowance, which is small against the torques (N m) and reported."""
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import load_scenario

    path = tmp_path / "inc-limits.yaml"
    path.write_text(INCREMENT_LIMITS)
    scenario, _ = load_scenario(path)
    seen = []
    loop = ClosedLoop(scenario, on_qp=lambda name, k, qp, result: seen.append((qp, result)))
    for _ in loop.run():
        pass
    assert len(seen) == scenario.simulation.steps
    allowances = []
    for qp, result in seen:
        assert result.converged and result.status == "solved", (result.status, result.residual)
        _same_residual(qp, result)
        info = result.info
        assert result.residual <= info["tolerance"]
        allowances.append(info["rounding_allowance"])
    assert 0.0 <= min(allowances) and max(allowances) < 1e-7


# ---------------------------------------------------------------- the active-set phase


def test_a_pattern_that_flips_releases_one_row_and_saturates_another():
    """Warm-started from the optimum of ``x1 <= 1`` active, on a QP whose optimum has
    ``x2 <= 1`` active instead: the start's piece gives row 1 a multiplier of the wrong
    sign, which is released, and row 2 is saturated; the answer is the optimum."""
    E = np.eye(2)
    first = QP(W=np.eye(2), c=[-2.0, 0.0], E=E, l=[-np.inf, -np.inf], h=[1.0, 1.0])
    flipped = QP(W=np.eye(2), c=[0.5, -2.0], E=E, l=[-np.inf, -np.inf], h=[1.0, 1.0])
    sdn = get_solver("sdn")
    start = sdn.solve(first)
    np.testing.assert_allclose(start.z, [-1.0, 0.0], atol=1e-12)
    r = sdn.solve(flipped, warm_start=start)
    assert r.converged and r.status == "solved" and r.iterations >= 2
    np.testing.assert_allclose(r.x, [-0.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(r.z, [0.0, -1.0], atol=1e-12)
    _same_residual(flipped, r)


@pytest.mark.parametrize("warm", [False, True])
def test_duplicate_dependent_and_weakly_active_rows(warm):
    """Rows the MPC's QPs have: the same row twice (a first cumulative torque row and the
    first increment row), a multiple of it, and a row at its bound with a zero multiplier
    (weakly active). The saturated rows' block stays nonsingular (a dependent row is not
    saturated), and the answer is the optimum, cold and warm from it."""
    E = np.array([[1.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    qp = QP(W=np.eye(2), c=[-2.0, 0.0], E=E, l=[-np.inf] * 4, h=[1.0, 1.0, 2.0, 0.0])
    sdn = get_solver("sdn")
    r = sdn.solve(qp)
    if warm:
        r = sdn.solve(qp, warm_start=r)
        assert r.iterations == 0
    assert r.converged and r.status == "solved"
    np.testing.assert_allclose(r.x, [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(qp.W @ r.x + qp.c, qp.E.T @ r.z, atol=1e-12)  # W x + c = E'z
    assert np.all(r.z <= 1e-12)  # upper bounds: z <= 0
    assert r.z[3] == pytest.approx(0.0, abs=1e-12)  # weakly active: no multiplier
    _same_residual(qp, r)


@pytest.mark.parametrize("seed", range(4))
def test_ill_conditioned_qps_with_active_rows(seed):
    """cond(W) = 1e8, 12 variables, 24 rows (2 of them equalities), 11-12 active at the
    optimum: solved, to the same x as DAQP (to 1e-6 of its scale), with the residual
    recomputed from the returned point."""
    rng = np.random.default_rng(100 + seed)
    qp = random_qp(rng, n=12, p=24, condition=1e8, equality_rows=2)
    r = get_solver("sdn").solve(qp)
    assert r.converged and r.status == "solved", (r.status, r.residual, r.iterations)
    assert r.residual <= r.info["tolerance"]
    _same_residual(qp, r)
    ref = get_solver("daqp").solve(qp)
    assert ref.converged
    assert np.count_nonzero(np.abs(ref.z) > 1e-9) >= 3  # constraints bind
    assert _close(r.x, ref.x, rel=1e-6), np.max(np.abs(r.x - ref.x))


@pytest.mark.parametrize("seed", range(4))
def test_qps_beyond_the_arithmetic_are_reported_as_they_are(seed):
    """cond(W) = 1e10 with costs of 1e5 (``random_qp``): on two of these four seeds the
    residual recomputed from the returned point cannot come below the threshold (1e-6 and
    1e-5 against 1e-8; the kernel before the active-set phase stopped there too). Whatever
    the outcome, it is told as it is: ``solved`` only within the tolerance, else the
    iteration limit with the residual above it."""
    rng = np.random.default_rng(100 + seed)
    qp = random_qp(rng, n=12, p=24, condition=1e10, equality_rows=2)
    r = get_solver("sdn").solve(qp)
    _same_residual(qp, r)
    if r.converged:
        assert r.status == "solved" and r.residual <= r.info["tolerance"]
    else:
        assert r.status in ("max_iter", "stalled") and r.residual > r.info["tolerance"]


def test_max_iter_inside_the_active_set_phase_is_reported_not_converged():
    """A generated QP that needs many changes of the pattern, given 3 iterations: the phase
    stops there and the answer is reported as not converged, with its residual."""
    name, qp = next((name, qp) for name, qp in HARD if get_solver("sdn").solve(qp).iterations > 10)
    r = get_solver("sdn", max_iter=3).solve(qp)
    assert not r.converged and r.status == "max_iter" and r.iterations == 3
    assert r.residual > r.info["tolerance"]
    _same_residual(qp, r)


def test_every_iteration_limit_gives_the_optimum_or_says_it_did_not():
    """From 1 to 40 iterations on a hard QP: never a half-converged answer called solved."""
    _, qp = HARD[5]
    ref = get_solver("daqp").solve(qp)
    for limit in range(1, 41):
        r = get_solver("sdn", max_iter=limit).solve(qp)
        _same_residual(qp, r)
        if r.converged:
            assert r.residual <= r.info["tolerance"] and r.iterations <= limit
            assert _close(r.x, ref.x, rel=1e-5)
        else:
            assert r.status == "max_iter" and r.iterations == limit
            assert r.residual > r.info["tolerance"]


def _crowded_cases() -> list[tuple[str, QP, np.ndarray]]:
    """The crowded QPs of ``tests/sdn_crowded_qps.npz``: (label, QP, warm start ``z0``, empty
    for a cold start). Recorded with ``ClosedLoop(..., on_qp=...)``: three of
    ``scenarios/trail-column8.yaml`` at its corners (13 variables, 85 rows: torque, increment,
    speed, turn-rate and separation rows, one safety slack whose ``s >= 0`` row carries a
    multiplier of about the penalty, 1e5; cond(W) 1.1e9-1.3e9), on which the accelerated
    iterations alone (the SDN before its active-set phase) stop at ``max_iter`` with the
    residual at 8e-4 to 7e-3 however many iterations they get; and the three QPs of
    ``benchmarks/antipodal-swap8.yaml`` that need the most iterations, cold (116, 106) and
    warm from the previous answer (99)."""
    from paths import ROOT

    data = np.load(ROOT / "tests" / "sdn_crowded_qps.npz")
    labels = sorted({key.split(".")[0] for key in data.files})
    cases = []
    for label in labels:
        W, c, E, l, h, z0 = (data[f"{label}.{key}"] for key in ("W", "c", "E", "l", "h", "z0"))
        cases.append((label, QP(W=W, c=c, E=E, l=l, h=h), z0))
    return cases


CROWDED = _crowded_cases()


@pytest.mark.parametrize("label, qp, z0", CROWDED, ids=[c[0] for c in CROWDED])
def test_crowded_safety_qps_are_solved_within_the_iteration_budget(label, qp, z0):
    """Each crowded QP is solved to DAQP's answer, by the active-set phase (within its cap
    of 4 (p + n) iterations, far inside the default ``max_iter`` of 2000), single and in a
    batch."""
    daqp = pytest.importorskip("daqp")
    sense = np.where(qp.l == qp.h, 5, 0).astype(np.int32)
    x_ref, _, flag, _ = daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense)
    assert flag == 1
    sdn = get_solver("sdn")
    start = None if z0.size == 0 else type("Start", (), {"x": np.zeros(qp.n), "z": z0})()
    for r in (sdn.solve(qp, start), sdn.solve_batch([qp], [start])[0]):
        assert r.converged and r.status == "solved", (r.status, r.iterations, r.residual)
        assert r.iterations <= 4 * (qp.p + qp.n)
        assert r.residual <= r.info["tolerance"]
        _same_residual(qp, r)
        assert primal_residual(qp, r.x) <= 1e-6 and dual_residual(qp, r.x, r.z) <= 1e-6
        assert _close(r.x, np.asarray(x_ref), rel=1e-6), np.max(np.abs(r.x - x_ref))


@pytest.mark.parametrize("label, qp, z0", CROWDED[:2], ids=[c[0] for c in CROWDED[:2]])
def test_crowded_qps_short_of_their_budget_say_so(label, qp, z0):
    """With too few iterations for them the answer is not called solved: ``max_iter``, with
    the residual of the returned point above its threshold."""
    for max_iter in (1, 3):
        r = get_solver("sdn", max_iter=max_iter).solve(qp)
        assert not r.converged and r.status == "max_iter"
        assert r.iterations == max_iter
        assert r.residual > r.info["tolerance"]
        _same_residual(qp, r)


def test_the_results_of_a_batch_are_each_rows_result():
    """``_results`` (the batch's converged rows read at once) gives every row the ``Result``
    that ``_result`` gives it alone: solved, a residual above its threshold (``max_iter``), an
    infinite threshold (an overflow), a NaN residual, another status code."""
    from formcli.solvers import sdn, sdn_kernel

    n, p, tail = 3, 2, sdn._TAIL
    rng = np.random.default_rng(5)
    rows = rng.normal(size=(6, n + p + tail))
    at = n + p
    rows[:, at] = [4, 10, 7, 3, 0, 12]  # iterations
    rows[:, at + 1] = sdn_kernel._SOLVED
    rows[:, at + 2] = [1e-8, 1e-3, 1e-8, np.nan, 1e-9, 1e-9]  # residual
    rows[:, at + 3] = [1e-6, 1e-6, np.inf, 1e-6, 1e-6, 1e-6]  # its threshold
    rows[:, at + 5] = [0.0, 0.0, 0.0, 0.0, np.inf, 0.0]  # dual residual
    rows[5, at + 1] = sdn_kernel._STALLED
    rows[5, at + 2] = 1.0
    batch = sdn._results(rows, n, p, "implicit")
    for row, result in zip(rows, batch, strict=True):
        alone = sdn._result(row, n, p, "implicit", None)
        for name in ("converged", "status", "iterations", "residual", "solve_time"):
            a, b = getattr(result, name), getattr(alone, name)
            assert a == b or (a != a and b != b), name
            assert type(a) is type(b), name
        np.testing.assert_array_equal(result.x, alone.x)
        np.testing.assert_array_equal(result.z, alone.z)
        assert result.info == alone.info
    assert [r.status for r in batch] == [
        "solved",
        "max_iter",
        "max_iter",
        "max_iter",
        "max_iter",
        "stalled",
    ]


def test_solve_stacked_reads_one_blocks_views_in_place_and_leaves_them_as_they_were(
    monkeypatch,
):
    """QPs written into ``pack_stacked``'s views (as the closed loop writes a step's) are
    solved from their block, not copied into another: the same answers, to the bit, as the
    same QPs stacked apart; the block is not changed."""
    from formcli.solvers import sdn
    from formcli.solvers.problem import pack_stacked

    rng = np.random.default_rng(12)
    qps = [random_qp(rng, n=6, p=12, condition=1e3, equality_rows=1) for _ in range(7)]
    block, *views = pack_stacked(7, 6, 12)
    for view, field in zip(views, ("W", "c", "E", "l", "h"), strict=True):
        view[...] = np.stack([getattr(q, field) for q in qps])
    kept = block.copy()
    solver = get_solver("sdn")
    apart = solver.solve_stacked(*(v.copy() for v in views), np.zeros((7, 12)))

    def no_copy(*args, **kwargs):
        raise AssertionError("the block was copied")

    monkeypatch.setattr(sdn.np, "concatenate", no_copy)
    in_place = solver.solve_stacked(*views, np.zeros((7, 12)))
    monkeypatch.undo()
    assert in_place.all_converged and apart.all_converged
    for name in ("x", "z", "iterations", "residual", "converged"):
        np.testing.assert_array_equal(getattr(in_place, name), getattr(apart, name))
    np.testing.assert_array_equal(block, kept)


def _packed_random_qps(rng: np.random.Generator, count: int) -> tuple[np.ndarray, list]:
    """``count`` random QPs of 6 variables and 12 rows written into ``pack_stacked``'s block,
    as the loop writes its QPs: the block and its views (W, c, E, l, h)."""
    from formcli.solvers.problem import pack_stacked

    qps = [random_qp(rng, n=6, p=12, condition=1e3, equality_rows=1) for _ in range(count)]
    block, *views = pack_stacked(count, 6, 12)
    for view, field in zip(views, ("W", "c", "E", "l", "h"), strict=True):
        view[...] = np.stack([getattr(q, field) for q in qps])
    return block, views


def test_a_warm_start_row_with_a_non_finite_entry_starts_its_qp_cold():
    """The loop hands the fleet's last multipliers over as they are (a view of the last
    results, NaN rows included): a row with a NaN or an infinity solves as from zeros, to the
    bit, and the other rows keep their warm start."""
    rng = np.random.default_rng(37)
    block, _ = _packed_random_qps(rng, 4)
    solver = get_solver("sdn")
    wide = rng.uniform(-1.0, 1.0, (4, 20))
    wide[1, 3], wide[2, 11] = np.nan, np.inf
    z0 = wide[:, 2:14]  # (a strided view, as the last results' z)
    cold = z0.copy()
    cold[1:3] = 0.0
    given = solver.solve_packed(block, 6, 12, z0)
    zeroed = solver.solve_packed(block, 6, 12, cold)
    assert given.all_converged
    for name in ("x", "z", "iterations", "residual"):
        np.testing.assert_array_equal(getattr(given, name), getattr(zeroed, name))


def test_solve_packed_solves_the_block_whose_views_were_filled_as_solve_stacked_does():
    """``solve_packed`` takes ``pack_stacked``'s block itself (the loop's QPs): the same
    answers, to the bit, as ``solve_stacked`` of its views, and the same refusal of a warm
    start of another size."""
    rng = np.random.default_rng(31)
    block, views = _packed_random_qps(rng, 5)
    solver = get_solver("sdn")
    z0 = rng.uniform(-1.0, 1.0, (5, 12))
    stacked = solver.solve_stacked(*views, z0)
    packed = solver.solve_packed(block, 6, 12, z0)
    assert packed.all_converged and len(packed) == 5
    for name in ("x", "z", "iterations", "residual", "converged"):
        np.testing.assert_array_equal(getattr(packed, name), getattr(stacked, name))
    with pytest.raises(ValueError, match="z0 has 11 entries; 5 QPs of 12 rows need 60"):
        solver.solve_packed(block, 6, 12, np.zeros(11))
    # a block of other QPs' rows, or flattened, is refused instead of read as these QPs
    with pytest.raises(ValueError, match=r"shape \(5, 138\); QPs of 6 variables and 11 rows"):
        solver.solve_packed(block, 6, 11, np.zeros(0))
    with pytest.raises(ValueError, match=r"shape \(690,\); .* rows of 138 numbers"):
        solver.solve_packed(block.reshape(-1), 6, 12, np.zeros(0))
