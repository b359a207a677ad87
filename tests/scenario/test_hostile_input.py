"""Hostile scenario files through `formcli validate` (issue 11, §2 rows 1-5, 7, 9): each ends
with exit 2, one clear error naming the file and the field, no traceback, nothing written.

The loader's own cases are in test_yaml_positions.py and test_text_input.py; these hold the
whole command to the contract.
"""

from __future__ import annotations

import os
import re

import pytest
from cli_helpers import assert_user_error, invoke
from paths import PAPER

from formcli.scenario.limits import MAX_FILE_BYTES, MAX_NODES, MAX_ROBOTS

PAPER_TEXT = PAPER.read_text(encoding="utf-8")


def _edit(old: str, new: str, text: str = PAPER_TEXT) -> str:
    """``text`` with the first ``old`` (a whole value, not a prefix of a longer one) replaced."""
    pattern = re.compile(re.escape(old) + r"(?![0-9.])")
    assert pattern.search(text), old
    return pattern.sub(new.replace("\\", "\\\\"), text, count=1)


def _validate(tmp_path, text: str, name: str = "hostile.yaml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    before = sorted(os.listdir(tmp_path))
    result = invoke("validate", path)
    assert sorted(os.listdir(tmp_path)) == before  # nothing written
    return path, result


def _one_error(result, path, *fragments: str) -> str:
    assert_user_error(result, str(path), *fragments)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines[0].startswith("error: "), result.output
    assert len(lines) == 1, result.output  # one problem, one line
    return lines[0]


# ---------------------------------------------------------------- rows 1-3: YAML structure


@pytest.mark.parametrize("depth", [40, 500, 20_000])
def test_deep_nesting(tmp_path, depth):
    path, result = _validate(tmp_path, "robots: " + "[" * depth + "]" * depth)
    _one_error(result, path, "nests lists and mappings more than 32 deep")


@pytest.mark.parametrize(
    "text", ["robots: &r [*r]", "robots:\n  - &a {name: a, initial_state: *a}\n"]
)
def test_self_referencing_anchor(tmp_path, text):
    path, result = _validate(tmp_path, text)
    _one_error(result, path, "refers to its own anchor")


@pytest.mark.parametrize("merge", ["5", "[1, 2]", "text", "[{x: 1}, 3]"])
def test_bad_merge_key(tmp_path, merge):
    text = _edit("  - name: leader\n", f"  - name: leader\n    <<: {merge}\n")
    path, result = _validate(tmp_path, text)
    line = _one_error(result, path, "for merging")
    merge_line = text.splitlines().index(f"    <<: {merge}") + 1
    assert f"{path}:{merge_line}:" in line  # the line of the merge key


def test_a_good_merge_key_is_used(tmp_path):
    text = _edit("robots:\n", "defaults: &robot {mass: 2.5}\nrobots:\n")
    text = _edit("  - name: follower1\n", "  - name: follower1\n    <<: *robot\n", text)
    path, result = _validate(tmp_path, text)
    assert result.exit_code == 2  # `defaults` is not a key of a scenario...
    assert "defaults: unknown key" in result.output  # ...and is the only problem
    assert "merging" not in result.output


# ------------------------------------------------------------------ row 4: unbounded input


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")
def test_a_device(tmp_path):
    result = invoke("validate", "/dev/zero")
    assert_user_error(result, "/dev/zero", "character device, not a regular file")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_does_not_block(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    assert_user_error(invoke("validate", fifo), str(fifo), "FIFO")


def test_a_file_over_the_size_limit_is_not_parsed(tmp_path):
    # a list of more items than MAX_NODES, in more bytes than MAX_FILE_BYTES: refused before
    # parsing, by its size
    items = MAX_FILE_BYTES // 3 + 1
    assert items > MAX_NODES
    path, result = _validate(tmp_path, "robots: [" + "1, " * items + "]")
    _one_error(result, path, f"larger than {MAX_FILE_BYTES:,} bytes")


def test_a_list_over_the_node_limit(tmp_path, monkeypatch):
    # the composer's bound at 100,000 nodes (composing the real 1,000,000 takes 8 s): the
    # same code refuses a list past it, within MAX_FILE_BYTES
    from formcli.scenario import yaml_positions

    monkeypatch.setattr(yaml_positions, "MAX_NODES", 100_000)
    assert MAX_NODES >= 100_000 and 2 * 150_000 + 10 < MAX_FILE_BYTES
    path, result = _validate(tmp_path, "robots: [" + "1," * 150_000 + "]")  # 300 KB
    _one_error(result, path, "more than 100,000 YAML nodes")


def test_alias_expansion_over_the_node_limit(tmp_path):
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    path, result = _validate(tmp_path, "\n".join(lines) + "\n" + PAPER_TEXT)
    _one_error(result, path, "YAML nodes (aliases are counted at every use)")


# ------------------------------------------------- row 5: booleans and YAML 1.1 numbers


@pytest.mark.parametrize(
    "old, new, field, found",
    [
        ("mass: 2.0", "mass: yes", "robots.0.mass", "'yes'"),
        ("mass: 2.0", "mass: true", "robots.0.mass", "True"),
        ("mass: 2.0", "mass: '2.0'", "robots.0.mass", "'2.0'"),
        ("control_horizon: 3", "control_horizon: true", "mpc.control_horizon", "True"),
        ("horizon: 20", "horizon: 1:20", "mpc.horizon", "'1:20'"),  # YAML 1.1: 80
        ("horizon: 20", "horizon: '20'", "mpc.horizon", "'20'"),
        ("horizon: 20", "horizon: 20.5", "mpc.horizon", "20.5"),
        ("dt: 0.05", "dt: on", "simulation.dt", "'on'"),
        ("Q: [100.0, 500.0, 0.1]", "Q: [100.0, yes, 0.1]", "mpc.Q.1", "'yes'"),
        ("start: [0.0, 0.0]", "start: [0.0, false]", "leader_reference.start.1", "False"),
        ("distance: 2.1", "distance: '2.1'", "formation.followers.0.distance", "'2.1'"),
        ("name: paper", "name: 5", "name", "5"),
        ("name: leader", "name: true", "robots.0.name", "True"),
        ("convention: lateral", "convention: 1", "formation.convention", "1"),
    ],
)
def test_types_are_strict(tmp_path, old, new, field, found):
    path, result = _validate(tmp_path, _edit(old, new))
    line = _one_error(result, path, f"{field}: ", f"(found {found})")
    assert re.search(re.escape(str(path)) + r":\d+:\d+: ", line), line


def test_yaml_1_2_integers(tmp_path):
    # 017 is 17 in YAML 1.2 (15 in YAML 1.1): within the horizon of 20, so valid
    path, result = _validate(tmp_path, _edit("control_horizon: 3", "control_horizon: 017"))
    assert result.exit_code == 0, result.output


# ------------------------------------------------------------ row 7: unbounded problem size


@pytest.mark.parametrize(
    "horizon, control_horizon, words",
    [
        (10_000_000, 3, "GiB of memory per QP"),
        (10_000, 10_000, "GiB of memory per QP"),
        (2_000, 2_000, "min at 2 GFLOP/s"),
        (10_000, 3, "numerically singular"),  # validated before, never solvable
    ],
)
def test_problems_that_cannot_run(tmp_path, horizon, control_horizon, words):
    text = _edit("horizon: 20", f"horizon: {horizon}")
    text = _edit("control_horizon: 3", f"control_horizon: {control_horizon}", text)
    # a run as long as the horizon (a longer horizon is an error of its own), on a straight
    # path: the paper's parabola outruns the robots' 2 m/s speed limit after 144 s, a
    # problem of its own too
    text = _edit("duration: 20.0", f"duration: {horizon * 0.05:g}", text)
    text = _edit("curvature: 0.00625", "curvature: 0.0", text)
    path, result = _validate(tmp_path, text)
    line = _one_error(result, path, words)
    assert "mpc" in line


@pytest.mark.parametrize("command", [("run", "--steps", "1"), ("compare", "--steps", "1")])
def test_run_and_compare_refuse_them_before_anything(tmp_path, command):
    path = tmp_path / "big.yaml"
    text = _edit("duration: 20.0", "duration: 5e5", _edit("horizon: 20", "horizon: 10000000"))
    path.write_text(text, encoding="utf-8")
    before = sorted(os.listdir(tmp_path))
    result = invoke(command[0], path, *command[1:])
    assert_user_error(result, str(path), "GiB of memory per QP")
    assert sorted(os.listdir(tmp_path)) == before


# --------------------------------------------------------------- row 9: sub-nanosecond dt


@pytest.mark.parametrize("dt", ["1e-300", "5e-10", "9.99e-10"])
def test_dt_below_the_log_resolution(tmp_path, dt):
    text = _edit("dt: 0.05", f"dt: {dt}")
    text = _edit("duration: 20.0", f"duration: {dt}", text)  # one step: only dt is wrong
    path, result = _validate(tmp_path, text)
    _one_error(result, path, "simulation.dt: must be at least 1e-09 s", "nanoseconds")


def test_dt_of_one_nanosecond_is_allowed(tmp_path):
    text = _edit("dt: 0.05", "dt: 1e-9")
    text = _edit("duration: 20.0", "duration: 1e-7", text)
    path, result = _validate(tmp_path, text)
    assert result.exit_code == 0, result.output


# ------------------------------------------------------------------ huge durations


@pytest.mark.parametrize(
    "duration, words",
    [
        ("1e300", "must be at most 1e+09 s"),
        ("1e8", "asks for 2e+09 steps"),
        ("5000000.05", "asks for 1e+08 steps"),
    ],
)
def test_huge_durations_read_short(tmp_path, duration, words):
    path, result = _validate(tmp_path, _edit("duration: 20.0", f"duration: {duration}"))
    line = _one_error(result, path, "simulation.duration", words)
    assert len(line) < 300 and not re.search(r"\d{12}", line)


# ------------------------------------------- extreme robot constants (found by the fuzzer)


def test_robot_constants_whose_product_underflows(tmp_path):
    # (the model's gains m r and r I were 0 in double precision; the ranges refuse both)
    text = _edit("mass: 2.0", "mass: 2e-300")
    text = _edit("wheel_radius: 0.05", "wheel_radius: 5e-302", text)
    path, result = _validate(tmp_path, text)
    assert_user_error(
        result,
        f"{path}:11:5: robots.0.mass: must be 0.001 to 100000 kg",
        f"{path}:12:5: robots.0.wheel_radius: must be 0.0001 to 10 m",
    )


def test_robot_constants_that_overflow_the_qp(tmp_path):
    # inside the physical range, yet the QP of this robot is singular
    path, result = _validate(tmp_path, _edit("inertia: 1.0", "inertia: 1e-9"))
    _one_error(result, path, "robot 'leader' is numerically singular", "check the robot")


@pytest.mark.parametrize(
    ("old", "new", "location", "words"),
    [
        ("mass: 2.0", "mass: 1e308", "robots.0.mass", "must be 0.001 to 100000 kg"),
        ("inertia: 1.0", "inertia: 1e300", "robots.0.inertia", "must be 1e-09 to 1e+07 kg·m²"),
        ("wheel_radius: 0.05", "wheel_radius: 1e300", "robots.0.wheel_radius", "0.0001 to 10 m"),
        ("half_axle: 0.05", "half_axle: 1e-300", "robots.0.half_axle", "0.0001 to 10 m"),
        ("R: [0.1, 0.1]", "R: [0.1, 1e-300]", "mpc.R.1", "must be 1e-09 to 1e+09"),
        ("horizon: 20", "horizon: 10000000000000000000000", "mpc.horizon", "less than or equal"),
        ("sqp_iterations: 1", "sqp_iterations: 10000000000", "mpc.sqp_iterations", "1000"),
    ],
)
def test_physically_absurd_values_are_refused(tmp_path, old, new, location, words):
    path, result = _validate(tmp_path, _edit(old, new))
    _one_error(result, path, f"{location}: ", words)


def test_every_shipped_scenario_is_inside_the_ranges():
    from paths import ROOT

    shipped = [*ROOT.glob("scenarios/*.yaml"), *ROOT.glob("benchmarks/*.yaml")]
    assert len(shipped) >= 8
    for scenario in shipped:
        result = invoke("validate", scenario)
        assert result.exit_code == 0, result.output


def test_data_given_as_python_keeps_its_strings():
    from formcli.scenario import scenario_from_data

    # written as YAML for the checks: "0o17" and "1e3" must stay text, not become numbers
    file = scenario_from_data({"name": "0o17", "robots": [{"name": "1e3"}]})
    assert file.scenario.name == "0o17" and file.scenario.robots[0].name == "1e3"


def test_a_fleet_over_the_robot_limit_is_one_error(tmp_path):
    """One problem at ``robots`` naming the limit and the fix, not one per robot (the rules
    across robots ran on all of them: 10,001 problems and 82 s)."""
    robots = "".join(f"- name: r{i}\n" for i in range(MAX_ROBOTS + 1))
    path, result = _validate(tmp_path, "robots:\n" + robots)
    _one_error(result, path, f"lists {MAX_ROBOTS + 1:,} robots", f"the {MAX_ROBOTS:,}", "split")
    assert ":2:" not in result.output  # located at the key robots (line 1), not an item


def test_the_limits_hold_a_fleet_of_ten_thousand():
    """Issue 22: 10,000 robots, and a file that lists them (a grid of
    examples/make_grid_formation.py: about 150 bytes and 20 nodes a robot) fit the limits."""
    assert MAX_ROBOTS >= 10_000
    assert MAX_FILE_BYTES >= 10_000 * 150 * 4 and MAX_NODES >= 10_000 * 20 * 4
