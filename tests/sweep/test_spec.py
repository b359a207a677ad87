"""Sweep files: dotted paths, grid and samples, every case validated before anything runs."""

from __future__ import annotations

import pytest
import yaml
from cli_helpers import assert_user_error, invoke
from sweep_helpers import write_sweep

from formcli.sweep import paths
from formcli.sweep.spec import SweepError, read_sweep

GRID = {
    "grid": {
        "robots.follower1.initial_state.x": [-2.0, -1.4, -0.8],
        "mpc.horizon": [20, 40],
    }
}


def test_paths_address_named_items_indices_and_create_mappings(paper_data):
    data = paths.with_values(
        paper_data,
        {
            "robots.follower1.initial_state.x": -3.0,
            "formation.followers.follower2.distance": 1.5,
            "mpc.Q.0": 7.0,
            "newsection.value": 1,
        },
    )
    assert data["robots"][1]["initial_state"]["x"] == -3.0
    assert data["formation"]["followers"][1]["distance"] == 1.5
    assert data["mpc"]["Q"][0] == 7.0
    assert data["newsection"] == {"value": 1}
    assert paper_data["robots"][1]["initial_state"]["x"] == -0.6  # the base is not changed
    assert paths.get_path(paper_data, "noise.seed") is paths.MISSING
    with pytest.raises(paths.PathError, match="no item named 'nobody'.*leader, follower1"):
        paths.get_path(paper_data, "robots.nobody.mass")
    with pytest.raises(paths.PathError, match="should be an index from 0 to 2"):
        paths.set_path(paper_data, "mpc.Q.5", 1.0)
    with pytest.raises(paths.PathError, match="not a dotted path"):
        paths.split("mpc..horizon")


def test_grid_is_every_combination_last_path_fastest(tmp_path):
    sweep = read_sweep(write_sweep(tmp_path, GRID))
    assert sweep.varied == ["robots.follower1.initial_state.x", "mpc.horizon"]
    assert [tuple(c.values.values()) for c in sweep.cases] == [
        (-2.0, 20),
        (-2.0, 40),
        (-1.4, 20),
        (-1.4, 40),
        (-0.8, 20),
        (-0.8, 40),
    ]
    data = sweep.case_data(sweep.cases[3])
    assert data["robots"][1]["initial_state"]["x"] == -1.4
    assert data["mpc"]["horizon"] == 40
    assert yaml.safe_load(sweep.case_text(sweep.cases[3]))["mpc"]["horizon"] == 40


def test_samples_are_seeded_crossed_or_added(tmp_path):
    body = {
        **GRID,
        "samples": {
            "n": 4,
            "seed": 7,
            "params": {
                "robots.follower2.initial_state.y": {"uniform": [-2.6, -1.4]},
                "mpc.control_horizon": {"choice": [1, 2, 3]},
            },
        },
    }
    crossed = read_sweep(write_sweep(tmp_path, body))
    assert len(crossed.cases) == 6 * 4
    again = read_sweep(write_sweep(tmp_path, body))
    assert [c.values for c in crossed.cases] == [c.values for c in again.cases]
    ys = [c.values["robots.follower2.initial_state.y"] for c in crossed.cases]
    assert all(-2.6 <= y < -1.4 for y in ys)
    assert ys[:4] == ys[4:8]  # the same draws at every grid point
    assert {c.values["mpc.control_horizon"] for c in crossed.cases} <= {1, 2, 3}
    body["samples"]["combine"] = "add"
    added = read_sweep(write_sweep(tmp_path, body))
    assert len(added.cases) == 6 + 4
    assert "mpc.horizon" not in added.cases[7].values
    assert added.column_value(added.cases[7], "mpc.horizon") == 20  # the base's value
    body["samples"]["seed"] = 8
    other = read_sweep(write_sweep(tmp_path, body))
    assert [c.values for c in other.cases] != [c.values for c in added.cases]


def test_an_invalid_case_names_the_case_its_values_and_the_problem(tmp_path):
    path = write_sweep(tmp_path, {"grid": {"mpc.horizon": [20, 0], "robots.follower1.mass": [2.0]}})
    with pytest.raises(SweepError) as caught:
        read_sweep(path)
    text = str(caught.value)
    assert (
        f"{path}:3:3: grid.mpc.horizon: case 1 (mpc.horizon = 0, robots.follower1.mass = 2): "
        "mpc.horizon: should be greater than 0 (found 0)"
    ) in text
    assert "1 of the 2 cases is invalid; nothing was run" in text  # (singular verb)


def test_file_problems_are_located(tmp_path):
    path = write_sweep(
        tmp_path,
        {
            "grid": {"robots.nobody.mass": [1.0]},
            "samples": {"n": 2, "params": {"mpc.Q.0": {"uniform": [2.0, 1.0]}}},
        },
    )
    with pytest.raises(SweepError, match=r":9:7: samples.params.mpc.Q.0.uniform: the low"):
        read_sweep(path)
    path.write_text("scenario: base.yaml\ngrid:\n  robots.nobody.mass: [1.0]\n")
    with pytest.raises(SweepError, match=r":3:3: grid.robots.nobody.mass: robots has no item"):
        read_sweep(path)
    path.write_text("scenario: base.yaml\ngird: {}\n")
    with pytest.raises(SweepError, match=r":2:1: gird: unknown key"):
        read_sweep(path)
    path.write_text("scenario: missing.yaml\ngrid: {mpc.horizon: [5]}\n")
    with pytest.raises(SweepError, match=r":1:1: scenario: .*missing.yaml is not a file"):
        read_sweep(path)


def test_cli_refuses_an_invalid_sweep_and_writes_nothing(tmp_path):
    path = write_sweep(tmp_path, {"grid": {"robots.follower1.mass": [2.0, -1.0]}})
    out = tmp_path / "out"
    result = invoke("sweep", path, "--out", out, "--workers", "1")
    assert_user_error(result, "case 1 (robots.follower1.mass = -1)", "should be greater than 0")
    assert not out.exists()


def test_a_sweep_seed_sets_each_case_s_perturbation_seeds(tmp_path):
    body = {"grid": {"noise.position_m": [0.0, 0.01]}, "seed": 100}
    sweep = read_sweep(write_sweep(tmp_path, body))
    data = [sweep.case_data(c) for c in sweep.cases]
    assert [d["noise"] for d in data] == [
        {"seed": 100, "position_m": 0.0},
        {"seed": 101, "position_m": 0.01},
    ]
    assert [d["disturbance"]["seed"] for d in data] == [100, 101]
    assert [sweep.case_seed(c) for c in sweep.cases] == [100, 101]
    unseeded = read_sweep(write_sweep(tmp_path, {"grid": {"noise.position_m": [0.01]}}))
    assert unseeded.case_seed(unseeded.cases[0]) is None
    varied = read_sweep(write_sweep(tmp_path, {"grid": {"noise.seed": [3, 4]}, "seed": 9}))
    assert [varied.case_data(c)["noise"]["seed"] for c in varied.cases] == [3, 4]
    assert [varied.case_data(c)["disturbance"]["seed"] for c in varied.cases] == [9, 10]
    assert [varied.case_seed(c) for c in varied.cases] == [3, 4]


# --------------------------------------------- values that overflow or are not typed (issue 24)

_DRAW = {"robots.follower1.initial_state.x": {"uniform": [-1.0, 1.0]}}


@pytest.mark.parametrize(
    ("body", "location", "words"),
    [
        (
            {"samples": {"n": 2, "seed": 2**70, "params": _DRAW}},
            "samples.seed",
            "less than or equal to 9223372036854775807",
        ),
        (
            {"samples": {"n": 2, "seed": -1, "params": _DRAW}},
            "samples.seed",
            "greater than or equal to 0",
        ),
        # (a grid value beyond int64 is refused by the results' own check, which comes first)
        ({"grid": {"noise.seed": [2**70]}}, "grid.noise.seed", "beyond the 64-bit integers"),
        (
            {"grid": {"disturbance.seed": [2**70]}},
            "grid.disturbance.seed",
            "beyond the 64-bit integers",
        ),
        (
            {"grid": {"mpc.horizon": [20, 30]}, "seed": 2**63 - 1},
            "seed",
            "at most 9223372036854775806",
        ),
        (
            {"grid": {"solver.options.max_iter": [10**30]}},
            "grid.solver.options.max_iter",
            "beyond the 64-bit integers",
        ),
        ({"grid": {"solver.options.max_iter": [10**12]}}, "solver", "max_iter must be at most"),
        (
            {
                "samples": {
                    "n": 2,
                    "params": {"robots.follower1.initial_state.x": {"uniform": [-1e308, 1e308]}},
                }
            },
            "uniform",
            "beyond double precision",
        ),
        ({"samples": {"n": "3", "params": _DRAW}}, "samples.n", "valid integer"),
        (
            {"samples": {"n": 2, "params": {"mpc.horizon": {"randint": ["10", "20"]}}}},
            "randint.0",
            "valid integer",
        ),
        (
            {"samples": {"n": 2, "params": {"mpc.Q.0": {"normal": ["1", 0.1]}}}},
            "normal.0",
            "valid number",
        ),
        ({"grid": {"mpc.horizon": [20]}, "seed": "5"}, "seed", "valid integer"),
        ({"grid": {"mpc.Q.00": [1.0]}}, "grid.mpc.Q.00", "'00' should be an index"),
    ],
)
def test_values_that_overflow_or_have_another_type_are_errors(tmp_path, body, location, words):
    sweep_file = write_sweep(tmp_path, body)
    out = tmp_path / "out"
    result = invoke("sweep", sweep_file, "--out", out)
    assert_user_error(result, str(sweep_file), location, words)
    assert "Traceback" not in result.output and not out.exists()


@pytest.mark.parametrize(
    ("body", "changes", "where", "words"),
    [
        (
            {"grid": {"noise.seed": [99999999999999999999999]}},
            {},
            "grid.noise.seed",
            "beyond the 64-bit integers the results store",
        ),
        (
            {"grid": {"mpc.horizon": [10, 20]}, "seed": 2**63 - 1},
            {},
            "seed",
            "seed + case number must stay a 64-bit seed",
        ),
        (
            {"grid": {"solver.options.max_iter": [10**30]}},
            {},
            "grid.solver.options.max_iter",
            "beyond the 64-bit integers the results store",
        ),
        (
            {"grid": {"mpc.horizon": [10]}},
            {"noise": {"seed": 2**64}},
            "noise.seed",
            "should be less than or equal to 9223372036854775807",
        ),
    ],
)
def test_integers_beyond_int64_are_refused_before_any_case_runs(
    tmp_path, body, changes, where, words
):
    """Issue 25: an integer beyond int64 in a sweep (a grid over ``noise.seed``, a
    top-level ``seed`` whose cases' seeds overflow, a grid over ``solver.options.max_iter``)
    ran every case, then ``OverflowError`` in ``ResultsWriter.flush`` lost every result.
    Now exit 2 at validation, located at the key, nothing written."""
    path = write_sweep(tmp_path, body, **changes)
    out = tmp_path / "out"
    result = invoke("sweep", path, "--out", out, "--workers", "1")
    assert_user_error(result, words, str(path) if where != "noise.seed" else "base.yaml")
    assert f": {where}:" in result.output or f"{where}: " in result.output, result.output
    assert not out.exists()
