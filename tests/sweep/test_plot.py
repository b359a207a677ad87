"""`formcli plot DIR` on a sweep directory: map, line with bands, histograms, units."""

from __future__ import annotations

import matplotlib.image as mpimg
import pytest
from cli_helpers import assert_user_error, invoke
from sweep_helpers import write_sweep

from formcli.sweep import SWEEP_COPY
from formcli.sweep.case import run_case
from formcli.sweep.plot import axis_label, plot_sweep, unit_of
from formcli.sweep.results import ResultsWriter, make_row, schema
from formcli.sweep.spec import read_sweep


def sweep_dir(tmp_path, body: dict):
    """A sweep directory written in-process (cases run one by one, no cluster)."""
    sweep = read_sweep(write_sweep(tmp_path, body))
    out = tmp_path / "out"
    out.mkdir()
    (out / SWEEP_COPY).write_text(sweep.text)
    kinds = schema(sweep)
    writer = ResultsWriter(out, kinds)
    for case in sweep.cases:
        outcome = run_case(case.index, sweep.case_text(case))
        writer.add(make_row(sweep, case.index, outcome, kinds))
    writer.close()
    return out


def test_units_come_from_the_field_names():
    assert unit_of("robots.follower1.initial_state.x") == "m"
    assert unit_of("robots.follower1.initial_state.heading_deg") == "deg"
    assert unit_of("robots.leader.inertia") == "kg·m²"
    assert unit_of("noise.position_m") == "m"
    assert unit_of("mpc.Q.0") is None
    assert axis_label("mpc.horizon") == "mpc.horizon (steps)"


def test_two_grid_paths_draw_a_map_and_samples_histograms(tmp_path):
    body = {
        "grid": {
            "robots.follower1.initial_state.y": [1.6, 2.01],
            "mpc.horizon": [10, 20],
        },
        "samples": {
            "n": 2,
            "seed": 3,
            "params": {"robots.follower2.initial_state.x": {"uniform": [-0.8, -0.4]}},
        },
    }
    out = sweep_dir(tmp_path, body)
    result = invoke("plot", out)
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (out / "plots").iterdir())
    assert names == ["hist_robots.follower2.initial_state.x.png", "map_formation_reached.png"]
    image = mpimg.imread(out / "plots" / "map_formation_reached.png")
    assert image.shape[0] > 300 and image.shape[1] > 500
    other = plot_sweep(out, tmp_path / "figs", metric="max_abs_torque")
    assert [p.name for p in other] == [
        "map_max_abs_torque.png",
        "hist_robots.follower2.initial_state.x.png",
        "hist_max_abs_torque.png",
    ]


def test_one_grid_path_draws_a_line(tmp_path):
    out = sweep_dir(tmp_path, {"grid": {"mpc.horizon": [10, 20, 30]}})
    written = plot_sweep(out, metric="settle_time_s")
    assert [p.name for p in written] == ["line_settle_time_s.png"]


def test_bad_metric_and_plain_directories_are_user_errors(tmp_path):
    out = sweep_dir(tmp_path, {"grid": {"mpc.horizon": [10, 20]}})
    assert_user_error(invoke("plot", out, "--metric", "status"), "--metric status", "choose one of")
    assert_user_error(invoke("plot", tmp_path), "without results.parquet")
    with pytest.raises(FileNotFoundError):
        plot_sweep(tmp_path)
