"""``formcli plot LOG``: the paper's figures, formation errors and solver statistics, as PNG.

Figures (file names in :data:`FIGURES`), every robot of the log in each, time in seconds:

- ``fig2_trajectories.png``: formation trajectories in the x-y plane (m), with the root
  leader's reference path and the followers' desired positions (paper Fig. 2);
- ``fig3_right_torques.png``, ``fig4_left_torques.png``: right and left wheel torques (N·m;
  paper Figs. 3 and 4), with the torque limits as dashed lines when they are near the data;
- ``fig5_angular_speeds.png``: angular speeds omega (rad/s; paper Fig. 5);
- ``fig6_linear_speeds.png``: linear speeds u (m/s; paper Fig. 6);
- ``formation_errors.png``: each follower's distance error (m) and angle error (deg);
- ``solver_stats.png``: each robot's QP iterations, residual and solve time (ms) per step.

The figures are drawn with matplotlib's Agg renderer (no display needed). They are
regenerable from the log, so existing files of these names in the output directory are
overwritten; other files there are left alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer

from .console import console, fail

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .log_reader import RunLog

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
_RESIDUAL_FLOOR = 1e-16  # residuals of exactly 0 are drawn at this value on the log axis


def default_out_dir(log: Path) -> Path:
    """``<log stem>-plots/`` beside the log."""
    return log.with_name(f"{log.stem}-plots")


def plot_log(log_path: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Draw every figure of :data:`FIGURES` from a run log.

    Parameters
    ----------
    log_path : str or Path
        MCAP log written by ``formcli run`` (an unfinished log is plotted as far as it goes).
    out_dir : str or Path, optional
        Directory for the PNG files (created if missing); default ``<log stem>-plots/`` beside
        the log. Files of the same names are overwritten.

    Returns
    -------
    list of Path
        The files written, in the order of :data:`FIGURES`.

    Raises
    ------
    LogError
        The file is not a formcli run log, or it has no complete step.
    """
    log_path = Path(log_path)
    from .log_reader import LogError, read_log  # (mcap, protobuf: only when plotting)

    log = read_log(log_path)
    if log.steps == 0:
        raise LogError(f"{log_path} has no complete step to plot")
    out = default_out_dir(log_path) if out_dir is None else Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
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
        # fixed margins: a layout engine would draw every figure twice
        fig.subplots_adjust(left=0.14, right=0.97, bottom=0.1 if tall else 0.13, top=0.92)
        if tall:
            fig.subplots_adjust(hspace=0.12)
        draw(fig, log)
        fig.suptitle(f"{title} ({log.info.scenario_name}, {log.info.solver})")
        path = out / name
        fig.savefig(path)
        written.append(path)
    return written


def _colors(log: RunLog) -> dict[str, str]:
    return {name: f"C{i % 10}" for i, name in enumerate(log.robots)}


def _legend(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")


def _trajectories(fig: Figure, log: RunLog) -> None:
    ax = fig.add_subplot()
    colors = _colors(log)
    for name, r in log.robots.items():
        x, y = r.state[:, 0], r.state[:, 1]
        ax.plot(x, y, color=colors[name], label=name)
        ax.plot(x[:1], y[:1], "o", color=colors[name], markersize=4)
        if r.leader is None:
            ax.plot(
                r.reference[:, 0], r.reference[:, 1], "--", color="0.4", lw=1, label="reference"
            )
        else:
            ax.plot(
                r.reference[:, 0],
                r.reference[:, 1],
                ":",
                color=colors[name],
                lw=1,
                label=f"{name} desired",
            )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    _legend(ax)


def _signal(fig: Figure, log: RunLog, values, ylabel: str, wheel: int | None = None) -> None:
    ax = fig.add_subplot()
    colors = _colors(log)
    peak = 0.0
    for name, r in log.robots.items():
        v = values(r)
        ax.plot(r.time, v, color=colors[name], label=name)
        finite = v[np.isfinite(v)]
        if finite.size:
            peak = max(peak, float(np.max(np.abs(finite))))
    if wheel is not None and log.torque_limits is not None:
        for bound in (log.torque_limits[0][wheel], log.torque_limits[1][wheel]):
            # a limit far outside the data would squash the curves; show it when near
            if np.isfinite(bound) and abs(bound) <= 1.5 * peak:
                ax.axhline(bound, ls="--", color="0.3", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    _legend(ax)


def _formation_errors(fig: Figure, log: RunLog) -> None:
    top, bottom = fig.subplots(2, 1, sharex=True)
    colors = _colors(log)
    followers = [r for r in log.robots.values() if r.leader is not None]
    for r in followers:
        label = f"{r.name} (to {r.leader})"
        top.plot(r.time, r.distance_error, color=colors[r.name], label=label)
        bottom.plot(r.time, r.angle_error_deg, color=colors[r.name], label=label)
    if not followers:
        top.text(0.5, 0.5, "no followers in this run", ha="center", transform=top.transAxes)
    top.set_ylabel("distance error (m)")
    bottom.set_ylabel("angle error (deg)")
    bottom.set_xlabel("time (s)")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    _legend(top)


def _solver_stats(fig: Figure, log: RunLog) -> None:
    iters, residual, times = fig.subplots(3, 1, sharex=True)
    colors = _colors(log)
    for name, r in log.robots.items():
        iters.step(r.time, r.iterations, where="post", color=colors[name], label=name)
        res = np.where(r.residual > 0, r.residual, _RESIDUAL_FLOOR)
        residual.semilogy(r.time, res, color=colors[name], label=name)
        times.plot(r.time, r.solve_time_ms, color=colors[name], label=name)
    iters.set_ylabel("iterations (-)")
    residual.set_ylabel(f"residual (solver units;\n0 drawn at {_RESIDUAL_FLOOR:g})")
    times.set_ylabel("solve time (ms)")
    times.set_xlabel("time (s)")
    for ax in (iters, residual, times):
        ax.grid(True, alpha=0.3)
    _legend(iters)


def plot_command(
    log: Annotated[Path, typer.Argument(help="MCAP log written by `formcli run`.")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="Directory for the PNG files [default: LOG-STEM-plots/ beside LOG]."
        ),
    ] = None,
) -> None:
    """Draw the paper's figures (Figs. 2-6), formation errors and solver stats from a log."""
    if not log.exists():
        raise fail(f"{log}: the file does not exist; check the path")
    if log.is_dir():
        raise fail(f"{log} is a directory; give an MCAP log written by `formcli run`")
    from .log_reader import LogError

    target = default_out_dir(log) if out is None else out
    if target.exists() and not target.is_dir():
        raise fail(f"--out {target} is a file; give a directory for the figures")
    try:
        written = plot_log(log, target)
    except LogError as exc:  # its message names the file
        raise fail(str(exc)) from None
    except OSError as exc:
        raise fail(f"--out {target}: cannot write the figures ({exc})") from None
    for path in written:
        console.print(str(path), highlight=False)


__all__ = ["FIGURES", "default_out_dir", "plot_command", "plot_log"]
