"""`formcli compare`: both views on a short paper run, the JSON keys, logs and plot, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import assert_user_error, invoke
from formcli.solvers import QP, get_solver
from paths import PAPER, SCENARIOS

from formcli.compare.comparison import SameQPs, _warm
from formcli.compare.reference import (
    ACCURACY,
    ReferenceTally,
    Residuals,
    less_accurate,
    reference_note,
    residuals,
)
from formcli.log.reader import read_log, summarize

OFFSLOT = SCENARIOS / "offslot.yaml"
SOLVERS = "sdn,osqp,proxsuite,cvxpy"
STEPS = 20


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("compare")
    result = invoke(
        "compare", PAPER, "--solvers", SOLVERS, "--steps", STEPS, "--json", "--out-dir", out_dir
    )
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout), out_dir


def test_json_has_the_documented_keys(compared):
    data, _ = compared
    assert data["reference"] == "osqp"
    assert list(data["solvers"]) == SOLVERS.split(",")
    for s in data["solvers"].values():
        assert set(s["solve_time_ms"]) == {"median", "p99", "max"}
        assert set(s["iterations"]) == {"median", "max"}
        for key in (
            "not_converged",
            "max_input_diff",
            "max_primal_residual",
            "max_dual_residual",
            "max_duality_gap",
        ):
            assert key in s
        loop = s["closed_loop"]
        assert set(loop["final_distance_error_m"]) == {"follower1", "follower2"}
        assert "max_position_deviation_m" in loop
        assert s["qps"] == STEPS * 3


def test_every_solver_converges_and_agrees_with_the_reference(compared):
    data, _ = compared
    for name, s in data["solvers"].items():
        assert s["not_converged"] == 0, name
        assert s["closed_loop"]["not_converged"] == 0, name
        assert s["max_input_diff"] < 1e-6, name
        assert s["max_primal_residual"] < 1e-9, name
        assert s["closed_loop"]["max_position_deviation_m"] < 1e-6, name
        t = s["solve_time_ms"]
        assert 0 < t["median"] <= t["p99"] <= t["max"]
    osqp = data["solvers"]["osqp"]
    assert osqp["closed_loop"]["max_position_deviation_m"] == 0.0  # the reference run itself
    assert data["solvers"]["sdn"]["compile_time_s"] is not None
    assert data["solvers"]["cvxpy"]["warmup_time_ms"] > 0


def test_out_dir_has_a_log_per_solver_and_the_plot(compared):
    data, out_dir = compared
    for name in SOLVERS.split(","):
        log = out_dir / f"paper-{name}.mcap"
        assert data["solvers"][name]["closed_loop"]["log"] == str(log)
        summary = summarize(read_log(log))
        assert summary["solver"] == name and summary["steps"] == STEPS
        final = summary["robots"]["follower1"]["final_distance_error_m"]
        expected = data["solvers"][name]["closed_loop"]["final_distance_error_m"]["follower1"]
        assert final == pytest.approx(expected, abs=1e-12)
    png = out_dir / "paper-compare.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the files exist now: a second run needs --force
    again = invoke("compare", PAPER, "--solvers", "sdn", "--steps", 2, "--out-dir", out_dir)
    assert_user_error(again, "--out-dir", "--force")


def test_each_closed_loop_has_the_verdict_inspect_gives_its_log(compared):
    data, out_dir = compared
    for name in SOLVERS.split(","):
        verdict = data["solvers"][name]["closed_loop"]["formation"]
        assert verdict == summarize(read_log(out_dir / f"paper-{name}.mcap"))["formation"]
        assert verdict["reached"] is False  # 20 steps (0.95 s) are shorter than hold_s (2 s)
        safety = data["solvers"][name]["closed_loop"]["safety"]
        assert safety == summarize(read_log(out_dir / f"paper-{name}.mcap"))["safety"]
        assert safety["safe"] is True and safety["collisions"] == 0


def test_the_table_says_whether_each_closed_loop_formed():
    result = invoke("compare", PAPER, "--solvers", "sdn", "--steps", 60)  # 2.95 s >= hold 2 s
    assert result.exit_code == 0, result.output
    header = next(line for line in result.stdout.splitlines() if "formed" in line)
    row = next(
        line for line in result.stdout.splitlines() if line.startswith("│ sdn") and "yes" in line
    )
    assert header.index("formed") < len(row)


def test_table_output():
    result = invoke("compare", PAPER, "--solvers", "sdn,osqp", "--steps", 3)
    assert result.exit_code == 0, result.output
    for fragment in ("same QPs as osqp", "closed loop", "sdn", "osqp", "max |x-x_ref|"):
        assert fragment in result.stdout


def test_other_reference():
    result = invoke(
        "compare", PAPER, "--solvers", "osqp", "--reference", "sdn", "--steps", 3, "--json"
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["reference"] == "sdn" and list(data["solvers"]) == ["osqp"]


@pytest.mark.parametrize(
    "args, fragments",
    [
        (("--solvers", "sdn,nosuch"), ("--solvers", "nosuch", "osqp")),
        (("--solvers", ","), ("--solvers",)),
        (("--reference", "nosuch"), ("--reference", "nosuch")),
    ],
)
def test_bad_solver_names_exit_2(args, fragments):
    assert_user_error(invoke("compare", PAPER, "--steps", 1, *args), *fragments)


def test_missing_scenario_exits_2(tmp_path):
    missing = tmp_path / "none.yaml"
    assert_user_error(invoke("compare", missing, "--solvers", "sdn"), str(missing))


def test_same_qps_rotates_warms_up_and_warm_starts():
    hook = SameQPs({"sdn": {}, "osqp": {}})
    qp = QP(W=np.eye(2), c=[-3.0, 1.0], E=np.eye(2), l=[-1.0, -1.0], h=[1.0, 1.0])
    ref = get_solver("osqp").solve(qp)
    for step in range(3):
        for robot in ("a", "b"):
            hook(robot, step, qp, ref)
    for tally in hook.tallies.values():
        assert len(tally.times) == 6 and len(tally.warmup_times) == 2
        assert tally.not_converged == 0 and tally.max_input_diff < 1e-8
    assert hook.instance("sdn", "a") is not hook.instance("sdn", "b")
    warm = _warm(hook.instance("osqp", "a"), qp, ref)
    np.testing.assert_array_equal(warm.x, 0.0)
    np.testing.assert_array_equal(warm.z, ref.z)
    assert _warm(get_solver("cvxpy"), qp, ref) is None  # no warm-start support


def test_a_solver_that_does_not_converge_is_counted_not_fatal(write_scenario, paper_data):
    # the scenario's own solver options apply to that solver: a one-step SDN, and torque
    # limits that bind at the start (the leader accelerates)
    paper_data["solver"] = {"name": "sdn", "options": {"method": "euler", "max_iter": 1}}
    paper_data["mpc"]["torque_limits"] = {"min": [-0.1, -0.1], "max": [0.1, 0.1]}
    path = write_scenario(paper_data)
    result = invoke("compare", path, "--solvers", "sdn,osqp", "--steps", 3, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    sdn = data["solvers"]["sdn"]
    assert sdn["not_converged"] > 0 and sdn["closed_loop"]["not_converged"] > 0
    assert sdn["closed_loop"]["status"] == "completed" and sdn["closed_loop"]["steps"] == 3
    assert data["solvers"]["osqp"]["not_converged"] == 0


def _results(names: list[str]) -> dict:
    """A compare result of the documented shape, with values of every magnitude."""
    solvers = {}
    for i, name in enumerate(names):
        solvers[name] = {
            "solve_time_ms": {"median": 0.0561 + i, "p99": 0.0882 + i, "max": 1.4103 + i},
            "iterations": {"median": float(i), "max": 2 * i + 1},
            "iterations_reported": True,
            "not_converged": i,
            "max_input_diff": 1.1e-11 * (i + 1),
            "max_primal_residual": 0.0,
            "max_dual_residual": 2.2e-12 * (i + 1),
            "max_duality_gap": 3.3e-13 * (i + 1),
            "max_objective_gap": 4.4e-14 * (i + 1),
            "warmup_time_ms": 0.5,
            "compile_time_s": None,
            "closed_loop": {
                "final_distance_error_m": {"follower1": -1.13e-5 * (i + 1), "follower2": 2e-6},
                "final_angle_error_deg": {"follower1": 0.001, "follower2": -0.002},
                "max_position_deviation_m": 4.1e-13 * (i + 1),
                "torque_range_nm": {
                    "leader": {"tau_r": [-0.1737, 0.2678 + i], "tau_l": [-0.08, 0.2]}
                },
                "not_converged": 0,
                "steps": 400,
                "status": "completed",
                "message": "",
                "log": None,
            },
        }
    judged = ReferenceTally("osqp", {"eps_abs": 1e-9}, qps=1200)
    judged.less_accurate_than = {name: 0 for name in names}
    return {
        "reference": "osqp",
        "scenario": "paper",
        "steps": 400,
        "robots": 3,
        "solvers": solvers,
        "reference_accuracy": judged.summary(),
    }


@pytest.mark.parametrize("width", [80, 200])
def test_tables_fit_the_terminal_without_cutting_a_value(width):
    import io

    from rich.console import Console

    from formcli.compare import comparison as module

    names = ["sdn", "osqp", "proxsuite", "cvxpy", "daqp"]
    results = _results(names)
    buffer = io.StringIO()
    saved = module.console
    module.console = Console(file=buffer, width=width, color_system=None)
    try:
        module.print_tables(results)
    finally:
        module.console = saved
    text = buffer.getvalue()
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    for name, s in results["solvers"].items():
        assert name in text
        for q in ("median", "p99", "max"):
            assert f"{s['solve_time_ms'][q]:.3f}" in text
        for key in ("max_input_diff", "max_dual_residual", "max_duality_gap"):
            assert f"{s[key]:.2e}" in text
        loop = s["closed_loop"]
        assert f"{loop['final_distance_error_m']['follower1']:+.2e}" in text
        assert f"{loop['max_position_deviation_m']:.2e}" in text
        assert f"{loop['torque_range_nm']['leader']['tau_r'][1]:+.4f}" in text
    tables = text.count("┏")  # one per view when wide; split by concern at 80 columns
    assert tables == 2 if width == 200 else tables > 2


def test_figure_has_one_axis_per_quantity_with_units_and_writes_zeros(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from formcli.compare.comparison import plot

    kept = []
    save = Figure.savefig
    monkeypatch.setattr(
        Figure, "savefig", lambda fig, *a, **k: (kept.append(fig), save(fig, *a, **k))
    )
    results = _results(["sdn", "osqp", "daqp"])
    results["solvers"]["daqp"]["max_input_diff"] = 0.0  # the reference-like exact answer
    times = {name: np.full(10, 0.05 * (i + 1)) for i, name in enumerate(results["solvers"])}
    path = plot(results, times, tmp_path / "c.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = kept
    left, *accuracy = fig.get_axes()
    assert "whiskers: 1-99 %" in left.get_title() and "(ms)" in left.get_ylabel()
    assert len(accuracy) == 4
    titles = [ax.get_title() for ax in accuracy]
    for title, unit in zip(titles, ("N·m", "N·m)", "per N·m)", "(cost units)"), strict=True):
        assert unit in title, titles
    written = [[t.get_text() for t in ax.texts] for ax in accuracy]
    assert written[0] == ["1.1e-11", "2.2e-11", "0"]  # 0 written, not an invisible bar
    assert written[1] == ["0", "0", "0"]  # every primal residual of _results is 0


# ------------------------------- unconverged answers in closed loop: marked (issue 11, §2)

INFEASIBLE_LIMITS = {"min": [None, -0.1, None], "max": [None, 0.1, None]}  # followers at y = ±2


def test_closed_loop_records_no_torque_limit_excess_when_solved(compared):
    results, _ = compared
    for entry in results["solvers"].values():
        assert entry["closed_loop"]["max_torque_limit_excess_nm"] == 0.0


def test_torques_at_their_limits_to_solver_precision_are_valid():
    # offslot's follower runs at +-0.5 N·m; converged solvers land up to ~1e-9 beyond it,
    # which once marked every solver's closed loop NOT VALID
    result = invoke("compare", OFFSLOT, "--solvers", "sdn", "--steps", 20, "--json")
    assert result.exit_code == 0, result.output
    for entry in json.loads(result.stdout)["solvers"].values():
        loop = entry["closed_loop"]
        assert loop["not_converged"] == 0
        highest = max(
            max(abs(t) for t in r["tau_r"] + r["tau_l"]) for r in loop["torque_range_nm"].values()
        )
        assert highest == pytest.approx(0.5, abs=1e-6)  # the limits are reached
        assert loop["max_torque_limit_excess_nm"] == 0.0
    table = invoke("compare", OFFSLOT, "--solvers", "sdn", "--steps", 20)
    assert "NOT VALID" not in table.output


def test_unconverged_answers_applied_are_marked_plainly(write_scenario, paper_data):
    paper_data["mpc"]["output_limits"] = INFEASIBLE_LIMITS  # hard, cannot be met
    path = write_scenario(paper_data)
    result = invoke("compare", path, "--solvers", "sdn", "--steps", 3, "--json")
    assert result.exit_code == 0, result.output
    loop = json.loads(result.stdout)["solvers"]["sdn"]["closed_loop"]
    assert loop["not_converged"] > 0
    highest = max(
        max(abs(t) for t in r["tau_r"] + r["tau_l"]) for r in loop["torque_range_nm"].values()
    )
    assert loop["max_torque_limit_excess_nm"] == pytest.approx(highest - 0.5)
    result = invoke("compare", path, "--solvers", "sdn", "--steps", 3)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "sdn (NOT VALID)" in text
    assert "answers that did not converge were applied as they came" in text
    assert "exceed mpc.torque_limits by up to" in text and "not a valid controller's" in text


# ------------------------------------------- the reference judged by the same residuals


def _residuals(primal: float, dual: float, gap: float, floor: float = ACCURACY) -> Residuals:
    return Residuals((primal, dual, gap), (floor, floor, floor))


# offslot's numbers at cond(W) 1e9-1e11: OSQP "converged" with a dual residual of 5.8e-2
OSQP_ILL = _residuals(1.95e-9, 5.83e-2, 4.63e-2)
SDN_ILL = _residuals(7.2e-9, 6.7e-8, 2.7e-4)


def test_less_accurate_needs_a_residual_well_beyond_and_none_the_other_way():
    assert less_accurate(OSQP_ILL, SDN_ILL) and not less_accurate(SDN_ILL, OSQP_ILL)
    # each worse on one residual: neither is the less accurate
    mixed = _residuals(1e-3, 1e-9, 1e-9)
    assert not less_accurate(mixed, OSQP_ILL) and not less_accurate(OSQP_ILL, mixed)
    # within the accuracy floor, or within the factor: rounding, not a difference
    assert not less_accurate(_residuals(9e-7, 0.0, 0.0), _residuals(1e-15, 0.0, 0.0))
    assert not less_accurate(_residuals(5e-3, 0.0, 0.0), _residuals(1e-3, 0.0, 0.0))
    # a floor of ROUNDING x the QP's magnitude: DAQP's 2.5e-6 at ||W x|| 1e7 is rounding
    assert not less_accurate(_residuals(0.0, 2.5e-6, 1e-6, floor=1e-5), SDN_ILL)
    unusable = Residuals((np.inf,) * 3, (ACCURACY,) * 3, False)
    assert less_accurate(unusable, SDN_ILL) and not less_accurate(SDN_ILL, unusable)


def test_residuals_are_the_tables_and_infinite_for_a_non_finite_answer():
    qp = QP(W=np.eye(2), c=[-3.0, 1.0], E=np.eye(2), l=[-1.0, -1.0], h=[1.0, 1.0])
    exact = get_solver("osqp").solve(qp)
    found = residuals(qp, exact)
    assert found.finite and max(found.values) < 1e-9
    assert found.floors == (ACCURACY, ACCURACY, ACCURACY)  # a QP of magnitude 1
    exact.x = np.array([np.nan, 0.0])
    assert not residuals(qp, exact).finite and residuals(qp, exact).values[0] == np.inf


def test_same_qps_judges_the_reference_on_every_qp():
    qp = QP(W=np.eye(2), c=[-3.0, 1.0], E=np.eye(2), l=[-1.0, -1.0], h=[1.0, 1.0])
    exact = get_solver("osqp").solve(qp)
    off = get_solver("osqp").solve(qp)
    off.x = off.x + np.array([0.0, 1e-3])  # W x + c - E' z = 1e-3: a dual residual
    for reference, worse in ((exact, 0), (off, 6)):
        judged = ReferenceTally("osqp")
        hook = SameQPs({"sdn": {}, "osqp": {}}, judged)
        for step in range(3):
            for robot in ("a", "b"):
                hook(robot, step, qp, reference)
        assert judged.qps == 6 and judged.less_accurate_than == {"sdn": worse, "osqp": worse}
        assert judged.max_dual_residual == pytest.approx(1e-3 if worse else 0.0, abs=1e-9)
        assert judged.beyond_accuracy == worse
    note = reference_note(judged.summary(), lambda v: f"{v:.2e}")
    assert "LESS ACCURATE than sdn's on 6, osqp's on 6 of the 6 QPs" in note
    assert "dual res. 1.00e-03" in note and "--reference sdn" in note


@pytest.fixture(scope="module")
def ill_conditioned(tmp_path_factory):
    """offslot linearised about u(k-1) held: MPC QPs of cond(W) 1e9-1e11.

    Without the separation rows (``safety.avoid_robots: false``): the QPs this test was
    written for. With them the SDN is 1.9e-6 from DAQP on these QPs (measured; 1.3e-7
    without), which docs/SAFETY.md states."""
    path = tmp_path_factory.mktemp("ill") / "offslot-hold.yaml"
    text = OFFSLOT.read_text() + "mpc: {linearise: hold}\nsafety: {avoid_robots: false}\n"
    path.write_text(text)
    return path


def test_a_reference_less_accurate_than_the_sdn_is_said_so(ill_conditioned):
    # OSQP counts answers off by 1e-2 as converged here (its relative test); the table's
    # max |x-x_ref| then showed the SDN 3e-2 "off" with nothing saying whose error it was
    pytest.importorskip("daqp")
    result = invoke("compare", ill_conditioned, "--solvers", "sdn", "--steps", 60, "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    judged, sdn = data["reference_accuracy"], data["solvers"]["sdn"]
    assert data["reference"] == judged["solver"] == "osqp"  # the default is kept
    assert judged["options"]["eps_abs"] == judged["options"]["eps_rel"] == 1e-9  # tight
    assert judged["qps"] == sdn["qps"] == 180
    assert judged["less_accurate_than"]["sdn"] > 0
    assert judged["max_dual_residual"] > 1e4 * sdn["max_dual_residual"]
    assert sdn["max_input_diff"] > 1e-3  # the reference's error, as the note says
    table = invoke("compare", ill_conditioned, "--solvers", "sdn", "--steps", 60)
    text = " ".join(table.output.split())
    assert "reference osqp (audit_tol=1e-07, eps_abs=1e-09, eps_rel=1e-09" in text
    assert f"LESS ACCURATE than sdn's on {judged['less_accurate_than']['sdn']} of the 180" in text
    # an exact active-set reference: the SDN within 1e-6 and nothing said against DAQP
    result = invoke(
        "compare", ill_conditioned, "--solvers", "sdn", "--reference", "daqp", "--steps", 60,
        "--json",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["reference_accuracy"]["less_accurate_than"] == {"sdn": 0}
    assert data["solvers"]["sdn"]["max_input_diff"] < 1e-6


def test_an_accurate_reference_is_judged_and_cleared(compared):
    data, _ = compared
    judged = data["reference_accuracy"]
    assert judged["solver"] == "osqp" and judged["qps"] == STEPS * 3
    assert judged["not_converged"] == 0 and judged["qps_beyond_accuracy"] == 0
    assert judged["less_accurate_than"] == {name: 0 for name in SOLVERS.split(",")}
    assert 0 <= judged["max_dual_residual"] < ACCURACY


def test_counts_of_one_in_the_tables_and_notes_are_singular():
    from formcli.compare.comparison import _closed_loop_label, _unconverged_note

    qp = QP(W=np.eye(1), c=[-3.0], E=np.eye(1), l=[-1.0], h=[1.0])
    judged = ReferenceTally("osqp")
    SameQPs({"osqp": {}}, judged)("a", 0, qp, get_solver("osqp").solve(qp))
    note = reference_note(judged.summary(), lambda v: f"{v:.2e}")
    assert "not converged 0 of 1 QP," in note and "1 QPs" not in note

    one = _unconverged_note("sdn", 1, 0.0)
    assert one.startswith("sdn: 1 answer that did not converge was applied as it came")
    many = _unconverged_note("sdn", 2, 0.0)
    assert many.startswith("sdn: 2 answers that did not converge were applied as they came")
    assert _closed_loop_label("osqp", {"status": "aborted", "steps": 1}) == (
        "osqp (aborted after 1 step)"
    )


def test_compare_refuses_what_validate_and_run_refuse(write_scenario, paper_data):
    """Issue 25: a scenario with ``solver.on_failure: {fallback: nope}`` was run by
    ``compare`` (exit 0) though ``validate`` and ``run`` refuse it; now the same exit 2."""
    paper_data["solver"]["on_failure"] = {"fallback": "nope"}
    path = write_scenario(paper_data)
    for command in (("validate", path), ("run", path, "--steps", "1")):
        assert_user_error(invoke(*command), "solver.on_failure.fallback", "nope")
    result = invoke("compare", path, "--solvers", "sdn", "--steps", "2", "--json")
    assert_user_error(result, "solver.on_failure.fallback", "unknown solver 'nope'")
