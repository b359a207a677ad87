"""Property-based tests (hypothesis) of the scenario schema, the CLI and the SDN.

- random valid scenario files run a few steps through ``formcli run``;
- random invalid ones (one known mistake each) exit 2 through ``formcli validate`` with a
  message that names the field and its line; random YAML and random text never give a
  traceback;
- the SDN agrees with OSQP (eps 1e-10) on random feasible strictly convex QPs and never says
  it converged on random infeasible ones.
"""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import numpy as np
import yaml
from formcli.solvers import QP, get_solver
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from formcli.cli.main import app
from formcli.log.reader import read_log

runner = CliRunner()
FAST = settings(
    max_examples=20,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _cli(*args: str | Path):
    result = runner.invoke(app, [str(a) for a in args])
    assert "Traceback" not in result.output, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    return result


# ------------------------------------------------------------------ valid scenarios

names = st.lists(
    st.from_regex(r"[A-Za-z][A-Za-z0-9_.-]{0,7}", fullmatch=True),
    min_size=1,
    max_size=3,
    unique=True,
)


def _between(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


PEAK_SPEED = 1.8
"""The fastest a reference asks a root leader to go (m/s): clear of the default 2 m/s limit,
which validation enforces."""


@st.composite
def references(draw, duration: float) -> dict:
    """A reference no faster than :data:`PEAK_SPEED` for ``duration`` (s)."""
    kind = draw(st.sampled_from(["straight_quadratic", "line", "circle", "waypoints"]))
    if kind == "straight_quadratic":
        # speed = speed_x * sqrt(1 + (2 c (x - x0))^2), highest at the end of the run
        speed_x, start = draw(_between(0.2, 1.5)), draw(_between(-2, 5))
        bent = max(speed_x * duration - start, 1e-9)
        steepest = math.sqrt((PEAK_SPEED / speed_x) ** 2 - 1) / (2 * bent)
        bound = min(0.05, steepest)
        return {
            "type": kind,
            "speed_x": speed_x,
            "curve_start_x": start,
            "curvature": draw(_between(-bound, bound)),
        }
    if kind == "line":
        return {
            "type": kind,
            "heading_deg": draw(_between(-180, 180)),
            "speed": draw(_between(0.2, 1.5)),
        }
    if kind == "circle":
        return {
            "type": kind,
            "radius": draw(_between(1, 10)),
            "speed": draw(_between(0.2, 1.5)),
            "clockwise": draw(st.booleans()),
        }
    points = draw(st.lists(st.tuples(_between(-5, 5), _between(-5, 5)), min_size=2, max_size=4))
    assume(all(math.dist(a, b) > 1e-3 for a, b in zip(points, points[1:], strict=False)))
    return {"type": kind, "points": [list(p) for p in points], "speed": draw(_between(0.2, 1.5))}


@st.composite
def scenarios(draw) -> dict:
    """A valid scenario: a tree of 1-3 robots, any reference, short horizons."""
    robot_names = draw(names)
    limit = draw(_between(0.2, 1.0))
    robots = []
    for name in robot_names:
        robots.append(
            {
                "name": name,
                "mass": draw(_between(0.5, 5)),
                "wheel_radius": draw(_between(0.02, 0.2)),
                "half_axle": draw(_between(0.02, 0.3)),
                "inertia": draw(_between(0.1, 5)),
                "initial_state": {
                    "x": draw(_between(-5, 5)),
                    "y": draw(_between(-5, 5)),
                    "heading_deg": draw(_between(-180, 180)),
                    "speed": draw(_between(0, 1.5)),
                    "omega": draw(_between(-0.5, 0.5)),
                },
                "initial_torque": [draw(_between(-limit, limit)), draw(_between(-limit, limit))],
            }
        )
    followers = [
        {
            "name": name,
            "leader": draw(st.sampled_from(robot_names[:i])),
            "distance": draw(_between(0.5, 3)),
            "angle_deg": draw(_between(-180, 180)),
        }
        for i, name in enumerate(robot_names)
        if i > 0
    ]
    horizon = draw(st.integers(1, 8))
    dt = draw(st.sampled_from([0.02, 0.05, 0.1]))
    # at least as long as the horizon (a longer horizon is an error of its own)
    duration = round(dt * draw(st.integers(horizon, 400)), 10)
    return {
        "name": "random",
        "robots": robots,
        "formation": {
            "convention": draw(st.sampled_from(["lateral", "heading"])),
            "followers": followers,
        },
        "leader_reference": draw(references(duration)),
        "mpc": {
            "horizon": horizon,
            "control_horizon": draw(st.integers(1, horizon)),
            "Q": [draw(_between(1, 500)), draw(_between(0, 500)), draw(_between(0, 10))],
            "R": [draw(_between(0.01, 1)), draw(_between(0.01, 1))],
            "torque_limits": {"min": [-limit, -limit], "max": [limit, limit]},
            "linearise": draw(st.sampled_from(["shifted", "hold"])),
        },
        "simulation": {"dt": dt, "duration": duration},
        "solver": {
            "name": "sdn",
            "on_failure": draw(st.sampled_from(["hold", {"fallback": "osqp", "then": "hold"}])),
        },
    }


@FAST
@given(data=scenarios())
def test_random_valid_scenarios_run(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("valid")
    path = folder / "s.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    result = _cli("validate", path)
    assert result.exit_code == 0, result.output
    out = folder / "s.mcap"
    steps = min(3, round(data["simulation"]["duration"] / data["simulation"]["dt"]))
    result = _cli("run", path, "--out", out, "--steps", str(steps))
    assert result.exit_code == 0, result.output
    log = read_log(out)
    assert log.finished and log.result.status == "completed" and log.steps == steps
    assert not list(folder.glob(".*.partial"))


# ---------------------------------------------------------------- invalid scenarios


def _lines(text: str, needle: str) -> list[int]:
    pattern = re.compile(re.escape(needle) + r"(?![0-9A-Za-z_.])")
    return [i + 1 for i, t in enumerate(text.splitlines()) if pattern.search(t)]


# Each mistake: (applies to, mutate(data, draw) -> (location, needle, nth)): the message must
# name ``location`` at the line of the nth line holding ``needle`` (the mistake's own text).
def _negative_constant(data, draw):
    i = draw(st.integers(0, len(data["robots"]) - 1))
    key = draw(st.sampled_from(["mass", "wheel_radius", "half_axle", "inertia"]))
    data["robots"][i][key] = -1.23456
    return f"robots.{i}.{key}", "-1.23456", 0


def _unknown_key(data, draw):
    section = draw(st.sampled_from([("mpc",), ("simulation",), ("robots", 0), ()]))
    target = data
    for part in section:
        target = target[part]
    target["zz_typo"] = 1
    return ".".join(map(str, (*section, "zz_typo"))), "zz_typo:", 0


def _non_finite(data, draw):
    i = draw(st.integers(0, len(data["robots"]) - 1))
    key = draw(st.sampled_from(["x", "y", "speed"]))
    data["robots"][i]["initial_state"][key] = draw(st.sampled_from([math.nan, math.inf]))
    needle = ".nan" if math.isnan(data["robots"][i]["initial_state"][key]) else ".inf"
    return f"robots.{i}.initial_state.{key}", f"{key}: {needle}", 0


def _long_control_horizon(data, draw):
    data["mpc"]["control_horizon"] = data["mpc"]["horizon"] + 7
    return "mpc.control_horizon", f"control_horizon: {data['mpc']['horizon'] + 7}", 0


def _duplicate_name(data, draw):
    if len(data["robots"]) < 2:
        return None
    j = draw(st.integers(1, len(data["robots"]) - 1))
    root = data["robots"][0]["name"]
    data["robots"][j]["name"] = root
    return f"robots.{j}.name", f"- name: {root}", 1


def _unknown_leader(data, draw):
    if not data["formation"]["followers"]:
        return None
    k = draw(st.integers(0, len(data["formation"]["followers"]) - 1))
    data["formation"]["followers"][k]["leader"] = "ghost_zz"
    return f"formation.followers.{k}.leader", "leader: ghost_zz", 0


def _bad_dt(data, draw):
    data["simulation"]["dt"] = draw(st.sampled_from([0.0, -0.0123]))
    return "simulation.dt", f"dt: {data['simulation']['dt']}", 0


def _torque_outside(data, draw):
    i = draw(st.integers(0, len(data["robots"]) - 1))
    bad = round(data["mpc"]["torque_limits"]["max"][0] + 0.123456, 6)
    data["robots"][i]["initial_torque"][0] = bad
    return f"robots.{i}.initial_torque.0", f"- {bad}", 0


def _min_above_max(data, draw):
    limits = data["mpc"]["torque_limits"]
    limits["min"][1] = round(limits["max"][1] + 0.5, 6)
    return "mpc.torque_limits.min.1", f"- {limits['min'][1]}", 0


def _wrong_type(data, draw):
    key = draw(st.sampled_from(["horizon", "control_horizon"]))
    data["mpc"][key] = "ten_zz"
    return f"mpc.{key}", "ten_zz", 0


def _bad_policy(data, draw):
    data["solver"]["on_failure"] = "retry_zz"
    return "solver.on_failure", "retry_zz", 0


def _cycle(data, draw):
    followers = data["formation"]["followers"]
    if len(followers) < 2:
        return None
    followers[0]["leader"], followers[1]["leader"] = followers[1]["name"], followers[0]["name"]
    return "formation.followers.0.leader", f"leader: {followers[1]['name']}", 0


MISTAKES = [
    _negative_constant,
    _unknown_key,
    _non_finite,
    _long_control_horizon,
    _duplicate_name,
    _unknown_leader,
    _bad_dt,
    _torque_outside,
    _min_above_max,
    _wrong_type,
    _bad_policy,
    _cycle,
]


@settings(FAST, max_examples=60)
@given(data=scenarios(), mistake=st.sampled_from(MISTAKES), draw=st.data())
def test_random_invalid_scenarios_exit_2_naming_the_key_and_line(
    tmp_path_factory, data, mistake, draw
):
    bad = copy.deepcopy(data)
    found = mistake(bad, draw.draw)
    assume(found is not None)
    location, needle, nth = found
    text = yaml.safe_dump(bad, sort_keys=False)
    path = tmp_path_factory.mktemp("invalid") / "s.yaml"
    path.write_text(text)
    lines = _lines(text, needle)
    assert len(lines) > nth, (needle, text)
    result = _cli("validate", path)
    assert result.exit_code == 2, result.output
    output = " ".join(result.output.split())  # the console may wrap a long line
    assert re.search(rf"{re.escape(str(path))}:{lines[nth]}:\d+: {re.escape(location)}:", output), (
        location,
        lines[nth],
        result.output,
    )


json_like = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@FAST
@given(
    section=st.sampled_from(["robots", "mpc", "formation", "solver", "simulation"]), value=json_like
)
def test_random_values_in_a_section_never_crash(tmp_path_factory, paper_data, section, value):
    data = copy.deepcopy(paper_data)  # the fixture is shared by the examples
    data[section] = value
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    result = _cli("validate", path)
    assert result.exit_code in (0, 2), result.output
    if result.exit_code == 2:
        assert str(path) in " ".join(result.output.split())


@FAST
@given(text=st.text(max_size=200))
def test_random_text_never_crashes(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("text") / "s.yaml"
    path.write_text(text, encoding="utf-8")
    result = _cli("validate", path)
    assert result.exit_code == 2, result.output


# ------------------------------------------------------------------------------- QPs

_SDN = get_solver("sdn")
_OSQP = get_solver("osqp", eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=200_000)


def _feasible_qp(rng: np.random.Generator, n: int, p: int, equalities: int) -> QP:
    A = rng.standard_normal((n, n))
    W = A @ A.T + rng.uniform(0.1, 1.0) * np.eye(n)
    c = rng.standard_normal(n) * rng.uniform(0.1, 10)
    E = rng.standard_normal((p, n))
    x0 = rng.standard_normal(n)
    Ex0 = E @ x0
    l = Ex0 - rng.uniform(0, 1, p)
    h = Ex0 + rng.uniform(0, 1, p)
    side = rng.uniform(size=p)
    l[side < 0.15] = -np.inf
    h[side > 0.85] = np.inf
    rows = rng.permutation(p)[: min(equalities, p, n)]
    l[rows] = h[rows] = Ex0[rows]
    return QP(W=W, c=c, E=E, l=l, h=h)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 8),
    p=st.integers(0, 12),
    equalities=st.integers(0, 2),
)
def test_sdn_matches_osqp_on_random_feasible_qps(seed, n, p, equalities):
    qp = _feasible_qp(np.random.default_rng(seed), n, p, equalities)
    reference = _OSQP.solve(qp)
    assume(reference.converged)
    result = _SDN.solve(qp)
    assert result.converged and result.status == "solved", result
    scale = 1.0 + np.max(np.abs(reference.x))
    assert np.max(np.abs(result.x - reference.x)) <= 1e-6 * scale
    assert qp.objective(result.x) <= qp.objective(reference.x) + 1e-7 * (
        1 + abs(qp.objective(reference.x))
    )


def _infeasible_qp(rng: np.random.Generator, n: int, k: int, gap: float) -> QP:
    """Rows E_i x <= h_i (i < k) and a last row sum w_i E_i x >= sum w_i h_i + gap."""
    A = rng.standard_normal((n, n))
    W = A @ A.T + 0.5 * np.eye(n)
    c = rng.standard_normal(n)
    E = rng.standard_normal((k, n))
    h = rng.uniform(-1, 1, k)
    l = np.where(rng.uniform(size=k) < 0.5, -np.inf, h - rng.uniform(0.1, 2, k))
    w = rng.uniform(0.1, 2.0, k)
    E = np.vstack([E, w @ E])
    l = np.append(l, w @ h + gap)
    h = np.append(h, np.inf)
    return QP(W=W, c=c, E=E, l=l, h=h)


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 8),
    k=st.integers(1, 6),
    gap=st.floats(1e-3, 10),
)
def test_sdn_never_says_converged_on_random_infeasible_qps(seed, n, k, gap):
    qp = _infeasible_qp(np.random.default_rng(seed), n, k, gap)
    result = _SDN.solve(qp)
    assert not result.converged and result.status != "solved", result
    assert result.status in ("primal_infeasible", "max_iter", "stalled")
