"""`formcli plot DIR` on a sweep directory: map, line with bands, histograms, units."""

from __future__ import annotations

import matplotlib.image as mpimg
import pytest
from cli_helpers import assert_user_error, invoke
from sweep_helpers import finished_sweep

from formcli.sweep.plot import axis_label, plot_sweep, unit_of


def sweep_dir(tmp_path, body: dict):
    """A sweep directory written in-process (cases run one by one, no cluster)."""
    return finished_sweep(tmp_path, body)[1]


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


def test_sweep_figures_are_titled_readable_and_draw_what_their_legends_say(tmp_path):
    """Issue 23: no title naming the sweep; a line legend with 10-90 % and 25-75 % bands that
    were not drawn; a map of one green block without cell edges, its y axis at 10-70 for the
    values 20/40/60, in a red-green colour map."""
    from matplotlib.figure import Figure

    import formcli.sweep.plot as sweep_plot

    kept: dict[str, Figure] = {}
    real_save = sweep_plot._save

    def save(fig, path, title):
        kept[path.name] = fig
        return real_save(fig, path, title)

    body = {"grid": {"mpc.horizon": [20, 40, 60], "robots.follower1.initial_state.y": [2.0, 2.01]}}
    out = sweep_dir(tmp_path, body)
    sweep_plot._save = save
    try:
        plot_sweep(out, tmp_path / "map")
        (tmp_path / "line").mkdir()
        line_dir = sweep_dir(tmp_path / "line", {"grid": {"mpc.horizon": [20, 40, 60]}})
        plot_sweep(line_dir, tmp_path / "line-figs", metric="settle_time_s")
    finally:
        sweep_plot._save = real_save
    grid_map, line = kept["map_formation_reached.png"], kept["line_settle_time_s.png"]
    assert grid_map._suptitle.get_text() == "sweep out, scenario base.yaml"
    (ax, _colourbar) = grid_map.get_axes()
    assert [t.get_text() for t in ax.get_xticklabels()] == ["20", "40", "60"]
    mesh = ax.collections[0]
    assert mesh.get_cmap().name == sweep_plot.SHARE_CMAP
    assert len(mesh.get_edgecolor()) and mesh.get_linewidth()[0] > 0  # cell edges
    (line_ax,) = line.get_axes()
    labels = [t.get_text() for t in line_ax.get_legend().get_texts()]
    assert not any("%" in label for label in labels), labels  # one case per value: no band
    assert len(line_ax.collections) == 0
    assert [t.get_text() for t in line_ax.get_xticklabels()] == ["20", "40", "60"]
