"""``formcli plot LOG``: the paper's figures, formation errors and solver statistics, as PNG.

Figures (file names in :data:`FIGURES`), every robot of the log in each, time in seconds:

- ``fig2_trajectories.png``: formation trajectories in the x-y plane (m), each inside a
  pale band of its desired path (the root leader's reference, the followers' slots), the
  formation links at five instants, the scenario's obstacles (walls, circles, polygons; a
  moving circle dashed where it starts) and the largest distance from the desired path
  (paper Fig. 2);
- ``fig3_right_torques.png``, ``fig4_left_torques.png``: right and left wheel torques (N·m;
  paper Figs. 3 and 4), with the torque limits as dashed lines when they are near the data
  (always in the legend, "off the scale" when far);
- ``fig5_angular_speeds.png``: angular speeds omega (rad/s; paper Fig. 5);
- ``fig6_linear_speeds.png``: linear speeds u (m/s; paper Fig. 6);
- ``formation_errors.png``: each follower's distance error (m) and angle error (deg);
- ``solver_stats.png``: each robot's QP iterations, residual and solve time (ms) per step,
  residual and time on log axes (a residual of exactly 0 is a tick at the bottom of its
  axis, not a fake value).

Time series show the start transient (first :data:`TRANSIENT_S` s) in a panel of its own
beside the whole run (a start where nothing moves is drawn flat, not scaled to rounding noise;
tick labels carry no offset); robots differ in colour, line style and markers, so that curves that
coincide (the mirror-image followers) stay visible; legends sit under the axes.

The figures are drawn with matplotlib's Agg renderer (no display needed). They are
regenerable from the log, so existing files of these names in the output directory are
overwritten; other files there are left alone.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer

from formcli.errors import counted
from formcli.terminal.console import console, fail, printable, require_parent, warn

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from formcli.log.reader import RunLog

FIGURES: tuple[str, ...] = (
    "fig2_trajectories.png",
    "fig3_right_torques.png",
    "fig4_left_torques.png",
    "fig5_angular_speeds.png",
    "fig6_linear_speeds.png",
    "formation_errors.png",
    "solver_stats.png",
)
"""File names written by :func:`plot_log`, in order."""

_SIZE = (7.0, 4.2)  # inches
_DPI = 120
TRANSIENT_S = 1.5
"""Length (s) of the start-transient panel beside each time series (runs over 3x as long)."""
_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("", "o", "s", "^", "D", "v", "P", "X")
_LEGEND_MAX = 12  # robots; more get no per-robot legend
_LEGEND_COLUMNS = 3


def length_text(metres: float) -> str:
    """A length for a figure's note: metres from 1 m, millimetres below (``1.6 m``,
    ``310 mm``, ``1.2e-08 mm``), never ``1.6e+03 mm``."""
    if metres >= 1.0:
        return f"{metres:.3g} m"
    return f"{1e3 * metres:.3g} mm" if metres >= 1e-3 else f"{1e3 * metres:.2g} mm"


def default_out_dir(log: Path) -> Path:
    """``<log stem>-plots/`` beside the log."""
    return log.with_name(f"{log.stem}-plots")


def plot_log(
    log_path: str | Path,
    out_dir: str | Path | None = None,
    on_problem: Callable[[str], None] | None = None,
    force: bool = False,
) -> list[Path]:
    """Draw every figure of :data:`FIGURES` from a run log.

    Parameters
    ----------
    log_path : str or Path
        MCAP log written by ``formcli run`` (an unfinished log is plotted as far as it goes).
    out_dir : str or Path, optional
        Directory for the PNG files (created if missing, its parent must exist; never a
        link); default ``<log stem>-plots/`` beside the log.
    on_problem : callable, optional
        Called with each sentence on what of the log could not be read (``RunLog.problems``).
    force : bool
        Replace figures of the same names. Each figure is written as a run log is
        (:mod:`formcli.log_files`): never through a link, to ``.NAME.partial`` first, locked,
        then renamed; without ``force`` an existing figure is refused before any is drawn.

    Returns
    -------
    list of Path
        The files written, in the order of :data:`FIGURES`.

    Raises
    ------
    LogError
        The file is not a formcli run log, or it has no complete step.
    formcli.log_files.OutputPathError
        The directory or a figure's name cannot be written (a link, exists without
        ``force``, another formcli process writing it); nothing was written.
    """
    from formcli.log.files import OutputFile, check_output, output_dir
    from formcli.log.reader import LogError, read_log  # (mcap, protobuf: only when plotting)

    log_path = Path(log_path)
    log = read_log(log_path)
    if log.steps == 0:
        why = "".join(f"; {p}" for p in log.problems)
        raise LogError(f"{log_path} has no complete step to plot{why}")
    for problem in log.problems:
        if on_problem is not None:
            on_problem(f"{log_path}: {problem}")
    out = default_out_dir(log_path) if out_dir is None else Path(out_dir)
    if os.path.lexists(out):
        output_dir(out)
        for name in FIGURES:  # every figure's name before any is drawn
            check_output(out / name, force, "--out", "figure")
    output_dir(out)
    drawers = (
        _trajectories,
        lambda fig, log: _signal(
            fig, log, lambda r: r.torque[:, 0], "right wheel torque $\\tau_r$ (N·m)", 0
        ),
        lambda fig, log: _signal(
            fig, log, lambda r: r.torque[:, 1], "left wheel torque $\\tau_l$ (N·m)", 1
        ),
        lambda fig, log: _signal(fig, log, lambda r: r.state[:, 4], "angular speed ω (rad/s)"),
        lambda fig, log: _signal(fig, log, lambda r: r.state[:, 3], "linear speed u (m/s)"),
        _formation_errors,
        _solver_stats,
    )
    titles = (
        "Fig. 2: formation trajectories",
        "Fig. 3: right wheel torques",
        "Fig. 4: left wheel torques",
        "Fig. 5: angular speeds",
        "Fig. 6: linear speeds",
        "Formation errors",
        "Solver statistics",
    )
    from matplotlib.figure import Figure

    written = []
    for name, title, draw in zip(FIGURES, titles, drawers, strict=True):
        tall = name in ("formation_errors.png", "solver_stats.png")
        fig = Figure(figsize=(_SIZE[0], 6.5 if tall else _SIZE[1]), dpi=_DPI)
        draw(fig, log)
        fig.suptitle(f"{title} ({log.info.scenario_name}, {log.info.solver})")
        path = out / name
        with OutputFile(path, force, "--out", "figure") as file:
            fig.savefig(file.file, format="png")
        written.append(path)
    return written


def _style(index: int) -> dict:
    """Colour, line style, width and markers of the ``index``-th robot: robots that move
    alike (the mirror-image followers) stay distinguishable where their curves coincide."""
    return {
        "color": f"C{index % 10}",
        "ls": _STYLES[index % len(_STYLES)],
        "lw": max(2.2 - 0.45 * (index % len(_STYLES)), 0.9),
        "marker": _MARKERS[index % len(_MARKERS)],
        "markersize": 4,
        "markerfacecolor": "none",
        # markers spaced along the drawn curve, shifted per robot so that they never coincide
        "markevery": (0.02 + 0.031 * (index % 3), 0.093),
    }


def _styles(log: RunLog) -> dict[str, dict]:
    return {name: _style(i) for i, name in enumerate(log.robots)}


def _legend_below(fig: Figure, handles: list, labels: list[str], bottom: float) -> None:
    """The figure's legend in a row under the axes (it hides no data); ``bottom`` is where
    the axes end (fraction of the figure)."""
    if not handles:
        return
    if len(handles) > _LEGEND_MAX + 2:
        fig.text(0.5, 0.01, f"{len(handles)} series (legend omitted)", ha="center", va="bottom")
        return
    fig.legend(
        handles,
        labels,
        loc="lower center",
        ncol=min(len(handles), _LEGEND_COLUMNS),
        frameon=False,
        fontsize="small",
        bbox_to_anchor=(0.5, 0.0),
        handlelength=3.0,
    )


def _legend_rows(count: int) -> int:
    return 0 if count == 0 or count > _LEGEND_MAX + 2 else -(-count // _LEGEND_COLUMNS)


def _split_time(fig: Figure, log: RunLog, rows: int = 1, extra_legend: int = 0):
    """Axes in ``rows`` rows: the start transient (first :data:`TRANSIENT_S` s) on the left
    and the whole run on the right, or the whole run alone for a short run. Returns
    ``(transient, whole)``, lists of one axes per row (``transient`` empty when alone)."""
    duration = max(float(r.time[-1]) for r in log.robots.values()) + log.info.dt
    rows_of_legend = _legend_rows(len(log.robots) + extra_legend)
    bottom = 0.08 + 0.05 * rows_of_legend + (0.05 if rows == 1 else 0.0)
    top = 0.86 if rows == 1 else 0.9
    fig.subplots_adjust(left=0.12, right=0.97, top=top, bottom=bottom, wspace=0.22, hspace=0.15)
    if duration < 3 * TRANSIENT_S:
        whole = [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]
        for ax in whole[1:]:
            ax.sharex(whole[0])
        return [], whole, duration
    grid = fig.add_gridspec(rows, 2, width_ratios=(1, 2))
    transient = [fig.add_subplot(grid[i, 0]) for i in range(rows)]
    whole = [fig.add_subplot(grid[i, 1]) for i in range(rows)]
    for axes in (transient, whole):
        for ax in axes[1:]:
            ax.sharex(axes[0])
    for t_ax, w_ax in zip(transient, whole, strict=True):
        t_ax.set_xlim(0.0, TRANSIENT_S)
        w_ax.axvspan(0.0, TRANSIENT_S, color="0.85", alpha=0.6, lw=0, zorder=0)
    transient[0].set_title(f"start: first {TRANSIENT_S:g} s", fontsize="small")
    whole[0].set_title("whole run (start shaded)", fontsize="small")
    return transient, whole, duration


def _finish_time_axes(transient: list, whole: list) -> None:
    for axes in (transient, whole):
        for ax in axes:
            ax.grid(True, alpha=0.3)
        if axes:
            for ax in axes[:-1]:
                ax.tick_params(labelbottom=False)
            axes[-1].set_xlabel("time (s)")


QUIET_SHARE = 0.02
"""A start panel whose values span less than this share of the whole run's span shows that
share around them (a flat line), not the rounding noise of a signal that does not move."""


def _span(values: list[np.ndarray]) -> tuple[float, float] | None:
    values = [v[np.isfinite(v)] for v in values]
    values = [v for v in values if v.size]
    if not values:
        return None
    return min(float(v.min()) for v in values), max(float(v.max()) for v in values)


def _quiet_floor(low: float, high: float) -> float:
    """The least span (units of the data) that a panel of values in [low, high] shows: a
    signal constant but for rounding (1 + 1e-14, or 1e-16 about 0) is drawn flat at a tenth
    of its size (or of 1), never autoscaled to the noise."""
    return (
        0.2 * max(abs(low), abs(high), 1e-3)
        if high - low <= 1e-9 * max(abs(low), abs(high), 1.0)
        else 0.0
    )


def _set_y(ax: Axes, low: float, high: float, least: float) -> None:
    """y limits around [low, high], padded 6 %, at least ``least`` wide."""
    least = max(least, _quiet_floor(low, high))
    if high - low < least:
        middle = 0.5 * (low + high)
        low, high = middle - 0.5 * least, middle + 0.5 * least
        ax.set_ylim(low, high)
        return
    pad = 0.06 * (high - low)
    ax.set_ylim(low - pad, high + pad)


def _fit_y(transient: list, whole: list, series: list[tuple[np.ndarray, np.ndarray]]) -> None:
    """y ranges of a row of time series: the start panel from its own samples (sharing the
    whole run's range would hide the detail the panel is for), but at least
    :data:`QUIET_SHARE` of the whole run's span, and neither panel scaled to rounding noise;
    plain tick labels (no offset or multiplier, which collide with the panel's subtitle)."""
    overall = _span([v for _, v in series])
    if overall is None:
        return
    for ax in whole:
        _set_y(ax, *overall, 0.0)
    start = _span([v[t <= TRANSIENT_S] for t, v in series])
    for ax in transient:
        if start is not None:
            _set_y(ax, *start, QUIET_SHARE * (overall[1] - overall[0]))
    for ax in (*transient, *whole):
        ax.yaxis.set_major_formatter(_PlainTicks())


def _plain_tick(value: float, step: float) -> str:
    """A tick label without offset or multiplier: ``0.0004``, ``1.005``, ``5e-06``; a tick
    within rounding of 0 (less than a millionth of the tick step) is ``0``."""
    if abs(value) < 1e-6 * step:
        return "0"
    return f"{value:.6g}".replace("-", "\u2212")


class _PlainTicks:
    """A matplotlib formatter for :func:`_plain_tick` (made lazily: matplotlib is imported
    when plotting)."""

    def __new__(cls):
        from matplotlib.ticker import Formatter

        class Plain(Formatter):
            ticks: list[float] = []

            def set_locs(self, locs) -> None:
                self.ticks = [float(t) for t in locs if np.isfinite(t)]

            def __call__(self, value: float, pos: int | None = None) -> str:
                ticks = self.ticks
                step = float(np.min(np.diff(sorted(ticks)))) if len(ticks) > 1 else 1.0
                return _plain_tick(float(value), abs(step) or 1.0)

        return Plain()


def _trajectories(fig: Figure, log: RunLog) -> None:
    from matplotlib.lines import Line2D

    styles = _styles(log)
    xs = np.concatenate([r.state[:, 0] for r in log.robots.values()])
    ys = np.concatenate([r.state[:, 1] for r in log.robots.values()])
    span_x = float(np.ptp(xs)) or 1.0
    span_y = float(np.ptp(ys)) or 1.0
    # the axes take the data's own aspect (equal scales): no empty band above and below
    width = _SIZE[0]
    axes_w = 0.83 * width
    rows = _legend_rows(len(log.robots) + 2)
    height = min(max(axes_w * (span_y * 1.15) / (span_x * 1.05) + 1.4 + 0.25 * rows, 3.0), 7.0)
    fig.set_size_inches(width, height)
    bottom = (0.55 + 0.25 * rows) / height
    fig.subplots_adjust(left=0.12, right=0.97, top=1 - 0.45 / height, bottom=bottom)
    ax = fig.add_subplot()
    handles, labels = [], []
    band = {"lw": 7, "alpha": 0.25, "solid_capstyle": "round"}
    worst = (0.0, "", 0.0)  # m, robot, s
    final = 0.0  # m, largest distance at the last step
    for name, r in log.robots.items():
        style = styles[name]
        x, y = r.state[:, 0], r.state[:, 1]
        rx, ry = r.reference[:, 0], r.reference[:, 1]
        # the desired path as a wide pale band: the actual path runs inside it, both visible
        ax.plot(rx, ry, color=style["color"], **band)
        (line,) = ax.plot(x, y, color=style["color"], lw=1.2, ls=style["ls"])
        ax.plot(x[:1], y[:1], "o", color=style["color"], markersize=5)
        handles.append(line)
        labels.append(name)
        distance = np.hypot(x - rx, y - ry)
        if np.isfinite(distance).any():
            k = int(np.nanargmax(distance))
            if distance[k] > worst[0]:
                worst = (float(distance[k]), name, float(r.time[k]))
            final = max(final, float(np.nan_to_num(distance[-1])))
    # the formation at a few instants: each follower linked to its leader
    steps = len(next(iter(log.robots.values())).time)
    for k in np.linspace(0, steps - 1, 5).astype(int):
        for r in log.robots.values():
            if r.leader is not None and r.leader in log.robots:
                lead = log.robots[r.leader].state[k, :2]
                ax.plot([r.state[k, 0], lead[0]], [r.state[k, 1], lead[1]], color="0.55", lw=0.7)
    if log.info.obstacles:
        _obstacles(ax, log.info.obstacles)
        handles.append(Line2D([], [], color=_OBSTACLE_COLOR, lw=4))
        labels.append("obstacles")
    handles.append(Line2D([], [], color="0.5", **band))
    labels.append("desired path")
    handles.append(Line2D([], [], color="0.55", lw=0.7))
    labels.append("formation at 5 instants")
    ax.text(
        0.01,
        0.97,
        f"distance from the desired path: at most {length_text(worst[0])} ({worst[1]}, "
        f"t = {worst[2]:.2f} s), at the end {length_text(final)}",
        transform=ax.transAxes,
        va="top",
        fontsize="small",
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.03, 0.08)
    ax.grid(True, alpha=0.3)
    _legend_below(fig, handles, labels, bottom)


_OBSTACLE_COLOR = (0.55, 0.2, 0.2)  # the Foxglove scene's obstacle colour


def _obstacles(ax: Axes, obstacles: tuple) -> None:
    """The scenario's obstacles (``RunInfo.obstacles``) on the trajectories: a wall as its
    segment at its thickness, a circle, a polygon; a moving circle where it starts, dashed."""
    from matplotlib.patches import Circle, Polygon

    for obstacle in obstacles:
        if obstacle.kind == "wall":
            (x0, y0), (x1, y1) = obstacle.points
            length = float(np.hypot(x1 - x0, y1 - y0)) or 1.0
            nx, ny = -(y1 - y0) / length, (x1 - x0) / length  # unit normal
            half = obstacle.thickness / 2
            corners = [
                (x0 + half * nx, y0 + half * ny),
                (x1 + half * nx, y1 + half * ny),
                (x1 - half * nx, y1 - half * ny),
                (x0 - half * nx, y0 - half * ny),
            ]
            ax.add_patch(Polygon(corners, closed=True, color=_OBSTACLE_COLOR, lw=0.5, zorder=3))
        elif obstacle.kind == "polygon":
            ax.add_patch(
                Polygon(obstacle.points, closed=True, color=_OBSTACLE_COLOR, alpha=0.8, zorder=3)
            )
        else:  # a circle, or a moving circle at t = 0
            moving = obstacle.kind == "moving_circle"
            ax.add_patch(
                Circle(
                    obstacle.center,
                    obstacle.radius,
                    facecolor="none" if moving else _OBSTACLE_COLOR,
                    edgecolor=_OBSTACLE_COLOR,
                    ls="--" if moving else "-",
                    alpha=0.8,
                    zorder=3,
                )
            )


def _signal(fig: Figure, log: RunLog, values, ylabel: str, wheel: int | None = None) -> None:
    from matplotlib.lines import Line2D

    limits = wheel is not None and log.torque_limits is not None
    transient, whole, _ = _split_time(fig, log, extra_legend=int(limits))
    styles = _styles(log)
    peak = 0.0
    series = []
    handles, labels = [], []
    for name, r in log.robots.items():
        v = values(r)
        series.append((r.time, v))
        for ax in (*transient, *whole):
            # only the first axes carries the labels (the figure legend is built from them)
            label = name if ax is (transient or whole)[0] else None
            (line,) = ax.plot(r.time, v, label=label, **styles[name])
        handles.append(line)
        labels.append(name)
        finite = v[np.isfinite(v)]
        if finite.size:
            peak = max(peak, float(np.max(np.abs(finite))))
    near: list[float] = []
    if limits:
        bounds = [log.torque_limits[0][wheel], log.torque_limits[1][wheel]]
        bounds = [float(b) for b in bounds if np.isfinite(b)]
        if len(bounds) == 2 and bounds[0] == -bounds[1]:
            text = f"±{abs(bounds[0]):g} N·m"
        else:
            text = ", ".join(f"{b:+g}" for b in bounds) + " N·m"
        style = {"ls": (0, (6, 3)), "color": "0.15", "lw": 1.0}
        near = [b for b in bounds if abs(b) <= 1.5 * peak]
        for b in near:  # a limit far outside the data would squash the curves
            for ax in (*transient, *whole):
                ax.axhline(b, **style)
        if bounds:
            far = len(near) < len(bounds)
            handles.append(Line2D([], [], **style))
            labels.append(f"torque limits {text}" + (" (off the scale)" if far else ""))
    # the limits drawn near the data belong to the whole run's range, not the start's
    limit_series = (np.full(len(near), np.inf), np.array(near, dtype=float))
    _fit_y(transient, whole, [*series, limit_series])
    (transient or whole)[0].set_ylabel(ylabel)
    _finish_time_axes(transient, whole)
    _legend_below(fig, handles, labels, 0)


def _formation_errors(fig: Figure, log: RunLog) -> None:
    followers = [r for r in log.robots.values() if r.leader is not None]
    transient, whole, _ = _split_time(fig, log, rows=2)
    styles = _styles(log)
    first = (transient or whole)[0]
    if not followers:
        first.text(0.5, 0.5, "no followers in this run", ha="center", transform=first.transAxes)
    handles, labels = [], []
    for row, (key, ylabel) in enumerate(
        (("distance_error", "distance error (m)"), ("angle_error_deg", "angle error (deg)"))
    ):
        series = []
        for r in followers:
            v = getattr(r, key)
            series.append((r.time, v))
            for ax in (*transient[row : row + 1], whole[row]):
                label = f"{r.name} (to {r.leader})"
                (line,) = ax.plot(r.time, v, label=label, **styles[r.name])
            if row == 0:
                handles.append(line)
                labels.append(f"{r.name} (to {r.leader})")
        _fit_y(transient[row : row + 1], whole[row : row + 1], series)
        (transient or whole)[row].set_ylabel(ylabel)
    _finish_time_axes(transient, whole)
    _legend_below(fig, handles, labels, 0)


def _solver_stats(fig: Figure, log: RunLog) -> None:
    """Iterations (integer axis), residual and solve time, both on log axes: a residual of
    exactly 0 has no place there and is a tick at the bottom (said in the legend only when
    one is drawn), and one slow solve does not flatten every other to 0 on a linear axis."""
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator
    from matplotlib.transforms import blended_transform_factory

    rows = _legend_rows(len(log.robots) + 1)
    fig.subplots_adjust(left=0.14, right=0.97, top=0.92, bottom=0.09 + 0.035 * rows, hspace=0.12)
    iters, residual, times = fig.subplots(3, 1, sharex=True)
    styles = _styles(log)
    handles, labels = [], []
    at_bottom = blended_transform_factory(residual.transData, residual.transAxes)
    zeros = ticked = 0
    positive = []
    for name, r in log.robots.items():
        style = styles[name]
        (line,) = iters.step(r.time, r.iterations, where="post", label=name, **style)
        handles.append(line)
        labels.append(name)
        res = np.asarray(r.residual, dtype=float)
        shown = np.where(res > 0, res, np.nan)  # log axis: a zero has no place on it
        positive.append(res[res > 0])
        if np.isfinite(shown).any():  # markers spaced along an empty path would fail
            residual.plot(r.time, shown, **style)
        exact = res == 0
        zeros += int(exact.sum())
        if exact.any():
            residual.plot(
                r.time[exact],
                np.full(int(exact.sum()), 0.04),
                "|",
                color=style["color"],
                markersize=6,
                transform=at_bottom,
                clip_on=False,
            )
            ticked += int(exact.sum())
        spent = np.asarray(r.solve_time_ms, dtype=float)
        spent = np.where(spent > 0, spent, np.nan)  # (a skipped robot's 0: not a time)
        if np.isfinite(spent).any():
            times.plot(r.time, spent, **style)
    total = sum(len(r.residual) for r in log.robots.values())
    residual.set_yscale("log")
    times.set_yscale("log")
    if not any(p.size for p in positive):  # nothing to draw on a log axis: say so
        residual.set_ylim(1e-16, 1e-8)
        residual.text(
            0.5,
            0.5,
            f"every residual is exactly 0 ({zeros} of {counted(total, 'QP')}: ticks at the bottom)",
            transform=residual.transAxes,
            ha="center",
            va="center",
        )
    if ticked:
        handles.append(Line2D([], [], color="0.3", ls="none", marker="|", markersize=8))
        labels.append(f"residual exactly 0 ({counted(ticked, 'QP')}: ticks at the bottom)")
    iters.set_ylabel("iterations (-)")
    iters.yaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
    most = max((int(np.max(r.iterations, initial=0)) for r in log.robots.values()), default=0)
    iters.set_ylim(-0.5, max(most, 1) + 0.5 + 0.05 * most)
    residual.set_ylabel("residual\n(solver units)")
    times.set_ylabel("solve time (ms)")
    times.set_xlabel("time (s)")
    for ax in (iters, residual, times):
        ax.grid(True, alpha=0.3)
    _legend_below(fig, handles, labels, 0)


def plot_command(
    log: Annotated[Path, typer.Argument(metavar="LOG", help="MCAP log written by `formcli run`.")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Directory for the PNG files (created; its parent must exist).",
            show_default="LOG-STEM-plots/ beside LOG",
        ),
    ] = None,
    force: bool = False,
) -> None:
    """Draw the paper's figures (Figs. 2-6), formation errors and solver stats from a log."""
    from formcli.log.files import OutputPathError
    from formcli.log.reader import LogError, log_path_problem

    problem = log_path_problem(log)
    if problem is not None:
        raise fail(problem)
    target = default_out_dir(log) if out is None else out
    try:
        if target.exists() and not target.is_dir():
            raise fail(f"--out {target} is a file; give a directory for the figures")
        if not target.exists():
            require_parent("--out", target)
    except OSError as exc:
        raise fail(f"--out {target}: cannot use it for the figures ({exc.strerror})") from None
    try:
        written = plot_log(log, target, on_problem=warn, force=force)
    except LogError as exc:  # its message names the file
        raise fail(exc) from None
    except OutputPathError as exc:
        raise fail(exc) from None
    except OSError as exc:
        raise fail(f"--out {target}: cannot write the figures ({exc})") from None
    for path in written:
        console.print(printable(path), highlight=False)


__all__ = ["FIGURES", "default_out_dir", "plot_command", "plot_log"]
