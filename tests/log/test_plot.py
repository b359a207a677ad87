"""``formcli plot``: the paper's figures from a log, as PNG files with labelled axes and units."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_user_error
from log_records import make_info, make_step
from matplotlib.figure import Figure
from typer.testing import CliRunner

from formcli.cli.main import app
from formcli.golden import CASES
from formcli.log.plot import FIGURES, default_out_dir, length_text, plot_log
from formcli.log.writer import RunLogWriter
from formcli.records import RunSummary

runner = CliRunner()
PNG = b"\x89PNG\r\n\x1a\n"
PAPER_LOG = CASES[0].golden_path()  # a short run of scenarios/paper.yaml


def invoke(*args: object):
    return runner.invoke(app, [str(a) for a in args])


def synthetic_log(path: Path, n: int = 10) -> Path:
    info = make_info(n)
    with RunLogWriter(path, info) as w:
        for k in range(n):
            w.write_step(make_step(k, info))
        w.close(RunSummary("completed", n))
    return path


def test_plot_writes_the_figures_beside_the_log(tmp_path: Path) -> None:
    log = tmp_path / "paper-sdn.mcap"
    log.write_bytes(PAPER_LOG.read_bytes())
    result = invoke("plot", log)
    assert result.exit_code == 0, result.output
    out = tmp_path / "paper-sdn-plots"
    assert default_out_dir(log) == out
    assert sorted(p.name for p in out.iterdir()) == sorted(FIGURES)
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name
        assert str(out / name) in result.output


def test_the_paper_figures_are_named_as_in_the_paper() -> None:
    assert FIGURES[:5] == (
        "fig2_trajectories.png",
        "fig3_right_torques.png",
        "fig4_left_torques.png",
        "fig5_angular_speeds.png",
        "fig6_linear_speeds.png",
    )


def _figures(tmp_path: Path, monkeypatch, log: Path) -> dict[str, Figure]:
    figures: list[Figure] = []  # saved to partial files: named by the order of FIGURES
    save = Figure.savefig

    def keep(self: Figure, path, *args, **kwargs):
        figures.append(self)
        return save(self, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    written = plot_log(log, tmp_path / "figs")
    assert [p.name for p in written] == list(FIGURES)
    return dict(zip(FIGURES, figures, strict=True))


def test_axes_are_labelled_with_units(tmp_path: Path, monkeypatch) -> None:
    figures = _figures(tmp_path, monkeypatch, PAPER_LOG)
    assert list(figures) == list(FIGURES)  # written in this order
    units = {
        "fig2_trajectories.png": ["(m)"],
        "fig3_right_torques.png": ["(N·m)"],
        "fig4_left_torques.png": ["(N·m)"],
        "fig5_angular_speeds.png": ["(rad/s)"],
        "fig6_linear_speeds.png": ["(m/s)"],
        "formation_errors.png": ["(m)", "(deg)"],
        "solver_stats.png": ["(-)", "residual", "(ms)"],
    }
    for name, fig in figures.items():
        axes = fig.get_axes()
        ylabels = [ax.get_ylabel() for ax in axes]
        for unit, label in zip(units[name], ylabels, strict=False):
            assert unit in label, (name, ylabels)
        xlabel = axes[-1].get_xlabel()
        assert xlabel == ("x (m)" if name == "fig2_trajectories.png" else "time (s)"), name
        assert "paper" in fig.get_suptitle()
    # every robot is drawn in the paper's figures 3-6
    for name in FIGURES[1:5]:
        labels = figures[name].get_axes()[0].get_legend_handles_labels()[1]
        assert labels == ["leader", "follower1", "follower2"], name


def test_out_dir_and_overwrite(tmp_path: Path) -> None:
    log = synthetic_log(tmp_path / "run.mcap")
    out = tmp_path / "figs"  # created; a missing parent is an error (test below)
    assert invoke("plot", log, "--out", out).exit_code == 0
    first = (out / "fig3_right_torques.png").stat().st_mtime_ns
    (out / "notes.txt").write_text("mine")
    refused = invoke("plot", log, "--out", out)  # the rule of every output: --force replaces
    assert refused.exit_code == 2 and "pass --force" in refused.output, refused.output
    result = invoke("plot", log, "--out", out, "--force")
    assert result.exit_code == 0, result.output
    assert (out / "fig3_right_torques.png").stat().st_mtime_ns >= first
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize(
    ("content", "fragment"),
    [(None, "does not exist"), (b"hello\n", "not an MCAP file")],
)
def test_bad_log_exits_2(tmp_path: Path, content: bytes | None, fragment: str) -> None:
    log = tmp_path / "x.mcap"
    if content is not None:
        log.write_bytes(content)
    result = invoke("plot", log)
    assert result.exit_code == 2, result.output
    assert fragment in result.output and "Traceback" not in result.output
    assert not (tmp_path / "x-plots").exists()


def test_out_that_is_a_file_exits_2(tmp_path: Path) -> None:
    log = synthetic_log(tmp_path / "run.mcap")
    (tmp_path / "taken").write_text("")
    result = invoke("plot", log, "--out", tmp_path / "taken")
    assert result.exit_code == 2 and "is a file" in result.output


def test_out_needs_its_parent_like_every_command(tmp_path: Path) -> None:
    """One rule for outputs: the directory itself is created, missing parents are not."""
    log = synthetic_log(tmp_path / "run.mcap")
    result = invoke("plot", log, "--out", tmp_path / "a" / "b" / "c")
    assert result.exit_code == 2, result.output
    assert "does not exist; create it first" in result.output
    assert not (tmp_path / "a").exists()
    result = invoke("plot", log, "--out", tmp_path / "c")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "c" / FIGURES[0]).exists()


@pytest.fixture(scope="module")
def long_log(tmp_path_factory) -> Path:
    """A run long enough (8 s) for the start-transient panels."""
    out = tmp_path_factory.mktemp("long") / "paper.mcap"
    result = invoke(
        "run", PAPER_LOG.parents[2] / "scenarios" / "paper.yaml", "--out", out, "--steps", 160
    )
    assert result.exit_code == 0, result.output
    return out


def _legend_labels(fig: Figure) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_time_series_show_the_start_transient_beside_the_whole_run(
    tmp_path: Path, monkeypatch, long_log: Path
) -> None:
    from formcli.log.plot import TRANSIENT_S

    figures = _figures(tmp_path, monkeypatch, long_log)
    for name in FIGURES[1:6]:
        axes = figures[name].get_axes()
        rows = 2 if name == "formation_errors.png" else 1
        assert len(axes) == 2 * rows, name
        transient, whole = axes[0], axes[rows]
        assert transient.get_xlim() == (0.0, TRANSIENT_S), name
        assert whole.get_xlim()[1] > 7.0, name


def test_overlapping_robots_differ_in_style_and_legends_sit_outside_the_axes(
    tmp_path: Path, monkeypatch, long_log: Path
) -> None:
    figures = _figures(tmp_path, monkeypatch, long_log)
    for name, fig in figures.items():
        for ax in fig.get_axes():
            assert ax.get_legend() is None, name  # no legend over the data
        assert fig.legends, name
    lines = figures["fig6_linear_speeds.png"].get_axes()[0].get_lines()[:3]
    styles = {(line.get_linestyle(), line.get_marker()) for line in lines}
    assert len(styles) == 3  # the mirror-image followers' equal speeds stay visible


def test_torque_limits_are_in_the_legend_even_off_the_scale(
    tmp_path: Path, monkeypatch, long_log: Path
) -> None:
    figures = _figures(tmp_path, monkeypatch, long_log)
    for name in ("fig3_right_torques.png", "fig4_left_torques.png"):
        labels = _legend_labels(figures[name])
        assert "torque limits ±0.5 N·m (off the scale)" in labels, labels


def test_desired_paths_are_visible_around_the_actual_ones(
    tmp_path: Path, monkeypatch, long_log: Path
) -> None:
    fig = _figures(tmp_path, monkeypatch, long_log)["fig2_trajectories.png"]
    assert "desired path" in _legend_labels(fig)
    (ax,) = fig.get_axes()
    widths = sorted({line.get_linewidth() for line in ax.get_lines()})
    assert widths[-1] >= 4 * widths[0]  # a wide band under a thin line
    texts = [t.get_text() for t in ax.texts]
    assert any(t.startswith("distance from the desired path: at most") for t in texts)
    # the axes follow the data's aspect: little empty y range
    data = np.concatenate([line.get_xydata() for line in ax.get_lines() if len(line.get_xdata())])
    span = np.ptp(data, axis=0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert (y1 - y0) / span[1] < 1.4 and (x1 - x0) / span[0] < 1.4


def test_a_residual_of_zero_is_not_drawn_as_a_value(tmp_path: Path, monkeypatch) -> None:
    fig = _figures(tmp_path, monkeypatch, PAPER_LOG)["solver_stats.png"]
    residual = fig.get_axes()[1]
    assert residual.get_yscale() == "log"
    for line in residual.get_lines():  # no fake floor value (was 1e-16)
        y = np.asarray(line.get_ydata(), dtype=float)
        assert not np.any(np.isclose(y[np.isfinite(y)], 1e-16)), y
    texts = " ".join(t.get_text() for t in residual.texts)
    assert "exactly 0" in texts


def test_the_path_distance_note_reads_as_a_person_writes_lengths() -> None:
    # metres from 1 m, millimetres below; a 1.6 m start offset once read "1.6e+03 mm"
    assert length_text(1.6) == "1.6 m"
    assert length_text(0.31) == "310 mm"
    assert length_text(0.0094) == "9.4 mm"
    assert length_text(1.2e-11) == "1.2e-08 mm"


def _drawn_quiet(tmp_path: Path, start: np.ndarray, whole: np.ndarray) -> Figure:
    """A row of the time-series figures drawn from a start (first 1.5 s) and the rest."""
    from formcli.log.plot import _fit_y

    fig = Figure(figsize=(7, 4))
    t_ax, w_ax = fig.subplots(1, 2)
    t = np.arange(len(start) + len(whole)) * 0.05
    v = np.concatenate([start, whole])
    for ax in (t_ax, w_ax):
        ax.plot(t, v)
    t_ax.set_xlim(0, 1.5)
    _fit_y([t_ax], [w_ax], [(t, v)])
    fig.savefig(tmp_path / "quiet.png")  # (draws the tick labels)
    return fig


def test_a_start_where_nothing_moves_is_drawn_flat_not_scaled_to_rounding_noise(tmp_path):
    """Issue 23: start panels scaled to 1e-16 (an omega of rounding noise about 0) and to
    1e-14 + 1 (a speed of 1 m/s), the offset label over the panel's subtitle."""
    rng = np.random.default_rng(0)
    noise = 1e-16 * rng.standard_normal(30)
    moving = 0.0125 * np.sin(np.linspace(0, 6, 370))
    for start, rest, least in (
        (noise, moving, 0.02 * 0.025),  # the start: at least 2 % of the whole run's span
        (1.0 + 100 * noise, 1.0 + 100 * noise[:5], 0.1),  # constant: a tenth of its size
        (noise, noise[:5], 1e-4),  # zero but for rounding: a tenth of 1e-3
    ):
        fig = _drawn_quiet(tmp_path, start, rest)
        for ax in fig.get_axes():
            low, high = ax.get_ylim()
            assert high - low >= least * 0.999, (ax, low, high)
            assert ax.yaxis.get_offset_text().get_text() == ""  # no 1e-16 or 1e-14+1 above it
            labels = [t.get_text() for t in ax.get_yticklabels()]
            assert not any("e-1" in text for text in labels), labels
            assert "−0" not in labels and "-0" not in labels


def test_solve_times_are_on_a_log_axis_and_the_legend_matches_what_is_drawn(
    tmp_path: Path, monkeypatch
) -> None:
    """Issue 23: one 2 ms solve set a linear axis that put every other at 0; the legend had a
    "residual exactly 0" entry for ticks that were not drawn."""
    fig = _figures(tmp_path, monkeypatch, PAPER_LOG)["solver_stats.png"]
    iterations, residual, times = fig.get_axes()
    assert times.get_yscale() == "log"
    ticks = [line for line in residual.get_lines() if line.get_marker() == "|"]
    drawn = sum(len(line.get_xdata()) for line in ticks)
    labels = [label for label in _legend_labels(fig) if "exactly 0" in label]
    assert (drawn > 0) == bool(labels)
    if drawn:
        assert f"{drawn} QP" in labels[0]
    assert all(float(t).is_integer() for t in iterations.get_yticks())


@pytest.mark.parametrize("offset", [2**64 - 10, 2**63 - 3])
def test_plot_of_a_log_with_huge_step_numbers_is_not_a_traceback(tmp_path, offset):
    from foreign_logs import write_foreign_log

    log = write_foreign_log(tmp_path / "huge.mcap", 6, step_offset=offset)
    out = tmp_path / "plots"
    result = invoke("plot", log, "--out", out)
    assert "Traceback" not in result.output and "OverflowError" not in result.output
    if offset > 2**63 - 1:  # every step beyond int64
        assert_user_error(result, "has no complete step to plot", "step number beyond")
    else:  # the steps up to 2**63 - 1 are plotted, the others said
        assert result.exit_code == 0, result.output
        assert (out / "formation_errors.png").is_file()


def test_the_trajectories_draw_the_obstacles() -> None:
    """A wall is its segment at its thickness, a circle filled, a moving circle dashed where
    it starts (the doorway's figure in README)."""
    from formcli.log.plot import _obstacles
    from formcli.records import Obstacle

    ax = Figure().add_subplot()
    _obstacles(
        ax,
        (
            Obstacle(kind="wall", points=((14.0, -6.0), (14.0, -0.65)), thickness=0.1),
            Obstacle(kind="circle", center=(2.0, 1.0), radius=0.5),
            Obstacle(kind="moving_circle", center=(0.0, 3.0), radius=0.3, velocity=(1.0, 0.0)),
        ),
    )
    wall, circle, moving = ax.patches
    corners = wall.get_xy()[:4]
    assert np.allclose(np.sort(corners[:, 0]), [13.95, 13.95, 14.05, 14.05])
    assert np.allclose(np.sort(corners[:, 1]), [-6.0, -6.0, -0.65, -0.65])
    assert circle.center == (2.0, 1.0) and circle.radius == 0.5 and circle.get_fill()
    assert moving.get_linestyle() == "--" and moving.get_facecolor()[3] == 0.0
