"""Figures of a sweep directory (``formcli plot DIR``), as PNG files.

From ``DIR/results.parquet`` and ``DIR/sweep.yaml`` (which paths are a grid, which samples):

- two or more grid paths: ``map_METRIC.png``, the metric over the first two grid paths
  (x and y); with ``formation_reached``, the share of cases that formed: the region of
  attraction. Other varied paths are pooled (the mean over them is drawn). Cases that
  aborted or raised are crossed out;
- one grid path: ``line_METRIC.png``, the metric's median against it with 10-90 % and
  25-75 % quantile bands over the other varied paths, where they have a width (for
  ``formation_reached``, the share of cases that formed);
- no grid path and two or more sampled paths: ``map_METRIC.png`` as a scatter of the cases;
- sampled paths: ``hist_PATH.png`` for each (cases that formed, did not form, or failed,
  stacked; not for seeds), and ``hist_METRIC.png`` for a metric other than
  ``formation_reached``.

Axis labels carry the units of the scenario field (``robots.follower1.initial_state.x
(m)``); a few grid values get a tick each, at the value; every figure is titled with the
sweep and its scenario; maps use cividis and histograms Okabe and Ito's colours, both
readable with the common colour blindnesses; map cells have edges.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from formcli.sweep import RESULTS, SWEEP_COPY

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

DEFAULT_METRIC = "formation_reached"
#: Colour map of the share of cases that formed: cividis, read alike with the common colour
#: blindnesses (a red-green map is not) and in grey.
SHARE_CMAP = "cividis"
#: Histogram groups in Okabe and Ito's colour-blind-safe palette: formed, not formed, failed.
GROUP_COLOURS = ("#0072B2", "#E69F00", "#999999")
#: At most this many grid values get a tick each, at the value.
_TICKS_AT_VALUES = 15
_SIZE = (7.0, 5.0)  # inches
_DPI = 120

#: Units of the last part of a scenario path (``robots.NAME.initial_state.x``: m).
FIELD_UNITS = {
    "x": "m",
    "y": "m",
    "heading_deg": "deg",
    "angle_deg": "deg",
    "speed": "m/s",
    "speed_x": "m/s",
    "omega": "rad/s",
    "mass": "kg",
    "inertia": "kg·m²",
    "wheel_radius": "m",
    "half_axle": "m",
    "distance": "m",
    "radius": "m",
    "horizon": "steps",
    "control_horizon": "steps",
    "dt": "s",
    "duration": "s",
    "curvature": "1/m",
    "curve_start_x": "m",
    "position_m": "m",
    "torque_nm": "N·m",
    "bias_nm": "N·m",
    "distance_m": "m",
    "hold_s": "s",
}
_SUFFIX_UNITS = (("_deg", "deg"), ("_nm", "N·m"), ("_ms", "ms"), ("_m", "m"), ("_s", "s"))

METRIC_LABELS = {
    "formation_reached": "share of cases that formed",
    "max_abs_final_distance_error_m": "largest |final distance error| (m)",
    "max_abs_final_angle_error_deg": "largest |final angle error| (deg)",
    "settle_time_s": "settle time, slowest follower (s)",
    "max_abs_torque": "largest |torque| (N·m)",
    "solve_time_ms_median": "QP solve time, median (ms)",
    "solve_time_ms_p99": "QP solve time, p99 (ms)",
    "not_converged": "QPs not converged",
    "wall_s": "wall time of the case (s)",
    "seed": "seed",
}


class SweepPlotError(ValueError):
    """A sweep directory that cannot be drawn (``str()`` says why)."""


def unit_of(path: str) -> str | None:
    """The unit of a scenario path's value, None when it has none (a weight, a count)."""
    last = path.rsplit(".", 1)[-1]
    if last in FIELD_UNITS:
        return FIELD_UNITS[last]
    for suffix, unit in _SUFFIX_UNITS:
        if last.endswith(suffix):
            return unit
    return None


def axis_label(path: str) -> str:
    unit = unit_of(path)
    return path if unit is None else f"{path} ({unit})"


def varied_paths(directory: Path) -> tuple[list[str], list[str]]:
    """``(grid paths, sampled paths)`` of the sweep as run (``DIR/sweep.yaml``)."""
    try:
        spec = yaml.safe_load((directory / SWEEP_COPY).read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise SweepPlotError(f"{directory / SWEEP_COPY} cannot be read ({exc})") from None
    grid = list((spec.get("grid") or {}).keys())
    samples = spec.get("samples") or {}
    return grid, list((samples.get("params") or {}).keys())


def plot_sweep(
    directory: str | Path, out_dir: str | Path | None = None, metric: str = DEFAULT_METRIC
) -> list[Path]:
    """Draw the figures of a sweep directory.

    Parameters
    ----------
    directory : str or Path
        Written by ``formcli sweep --out DIR``.
    out_dir : str or Path, optional
        Directory of the PNG files (created if missing; its parent must exist), default
        ``DIR/plots``; files of the same names are overwritten.
    metric : str
        The results column that colours the map and the line.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    SweepPlotError
        No results, an unknown metric, or nothing varied that can be drawn.
    """
    import pyarrow.parquet as pq

    directory = Path(directory)
    table = pq.read_table(directory / RESULTS).sort_by("case")
    if table.num_rows == 0:
        raise SweepPlotError(f"{directory / RESULTS} has no rows to draw")
    grid, sampled = varied_paths(directory)
    numeric = [
        name
        for name in table.column_names
        if name not in ("case", *grid, *sampled) and _is_numeric(table.schema.field(name).type)
    ]
    if metric not in numeric:
        raise SweepPlotError(
            f"--metric {metric}: not a numeric results column; choose one of {', '.join(numeric)}"
        )
    columns = {name: table.column(name).to_pylist() for name in table.column_names}
    failed = np.array([s != "completed" for s in columns["status"]], dtype=bool)
    values = _floats(columns[metric])
    title = sweep_title(directory)
    out = directory / "plots" if out_dir is None else Path(out_dir)
    out.mkdir(exist_ok=True)  # its parent exists: DIR, or checked by the command
    written: list[Path] = []
    numeric_grid = [p for p in grid if _is_numeric(table.schema.field(p).type)]
    if len(numeric_grid) >= 2:
        x, y = numeric_grid[:2]
        pooled = [p for p in (*grid, *sampled) if p not in (x, y)]
        fig = _grid_map(columns, x, y, metric, values, failed, pooled)
        written.append(_save(fig, out / f"map_{metric}.png", title))
    elif len(numeric_grid) == 1:
        fig = _line(columns, numeric_grid[0], metric, values, failed)
        written.append(_save(fig, out / f"line_{metric}.png", title))
    numeric_sampled = [p for p in sampled if _is_numeric(table.schema.field(p).type)]
    if not numeric_grid and len(numeric_sampled) >= 2:
        x, y = numeric_sampled[:2]
        fig = _scatter_map(columns, x, y, metric, values, failed)
        written.append(_save(fig, out / f"map_{metric}.png", title))
    for path in sampled:
        if path.rsplit(".", 1)[-1] == "seed":
            continue  # seeds drawn for replicates: their histogram says nothing
        fig = _histogram(columns, path, failed)
        written.append(_save(fig, out / f"hist_{path}.png", title))
    if sampled and metric != "formation_reached":
        fig = _metric_histogram(metric, values, failed)
        written.append(_save(fig, out / f"hist_{metric}.png", title))
    if not written:
        raise SweepPlotError(
            f"{directory}: nothing to draw (the sweep varies no numeric path: "
            f"{', '.join(grid + sampled) or 'none'})"
        )
    return written


def _is_numeric(kind: Any) -> bool:
    import pyarrow as pa

    return bool(
        pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_boolean(kind)
    )


def _floats(values: list) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def _figure() -> tuple[Figure, Axes]:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=_SIZE, dpi=_DPI)
    return fig, fig.add_subplot()


def sweep_title(directory: Path) -> str:
    """The figures' title: the sweep (its directory) and its base scenario's file."""
    try:
        spec = yaml.safe_load((directory / SWEEP_COPY).read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError):
        spec = {}
    scenario = spec.get("scenario") if isinstance(spec, dict) else None
    name = directory.resolve().name
    return f"sweep {name}" + (f", scenario {scenario}" if isinstance(scenario, str) else "")


def _save(fig: Figure, path: Path, title: str) -> Path:
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    return path


def _ticks_at_values(ax: Axes, axis: str, values: np.ndarray) -> None:
    """A tick at each grid value (20, 40, 60; not 10-70 in tens) when there are few."""
    if 0 < values.size <= _TICKS_AT_VALUES:
        (ax.set_xticks if axis == "x" else ax.set_yticks)(values)
        labels = [f"{v:g}" for v in values]
        span = float(values.max() - values.min())
        crowded = values.size > 1 and float(np.min(np.diff(np.sort(values)))) < 0.07 * span
        if axis == "x" and crowded:  # close values (1.8, 2.01, 2.2): slanted, not overlapping
            ax.set_xticklabels(labels, rotation=45, ha="right", rotation_mode="anchor")
        else:
            (ax.set_xticklabels if axis == "x" else ax.set_yticklabels)(labels)


def _metric_label(metric: str) -> str:
    return METRIC_LABELS.get(metric, axis_label(metric))


def _grid_map(
    columns: dict,
    x: str,
    y: str,
    metric: str,
    values: np.ndarray,
    failed: np.ndarray,
    pooled: list[str],
) -> Figure:
    """The metric on the grid of ``x`` and ``y``: one cell per grid point (mean over the
    other varied paths' cases that completed), crossed where every case failed."""
    xs, ys = _floats(columns[x]), _floats(columns[y])
    ux, uy = np.unique(xs), np.unique(ys)
    cells = np.full((uy.size, ux.size), np.nan)
    dead = np.zeros_like(cells, dtype=bool)
    for i, yv in enumerate(uy):
        for j, xv in enumerate(ux):
            here = (xs == xv) & (ys == yv)
            ok = here & ~failed & np.isfinite(values)
            if np.any(ok):
                cells[i, j] = float(np.mean(values[ok]))
            dead[i, j] = bool(np.any(here)) and not np.any(here & ~failed)
    fig, ax = _figure()
    formed = metric == "formation_reached"
    mesh = ax.pcolormesh(
        _edges(ux),
        _edges(uy),
        cells,
        cmap=SHARE_CMAP if formed else "viridis",
        vmin=0.0 if formed else None,
        vmax=1.0 if formed else None,
        shading="flat",
        edgecolors="white",  # cell edges: a map where every case formed is not one block
        linewidth=0.8,
    )
    _ticks_at_values(ax, "x", ux)
    _ticks_at_values(ax, "y", uy)
    fig.colorbar(mesh, ax=ax, label=_metric_label(metric))
    for i, j in zip(*np.nonzero(dead), strict=True):
        ax.plot(ux[j], uy[i], marker="x", color="black", markersize=10)
    if np.any(dead):
        ax.plot([], [], "kx", label="aborted or error")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    title = "region of attraction" if formed else metric
    if pooled:
        title += f" (mean over {', '.join(pooled)})"
    ax.set_title(title, fontsize=10)
    return fig


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres (half-way between neighbours)."""
    if centres.size == 1:
        half = max(abs(centres[0]) * 0.05, 0.5)
        return np.array([centres[0] - half, centres[0] + half])
    mid = (centres[1:] + centres[:-1]) / 2
    return np.concatenate(
        [[centres[0] - (mid[0] - centres[0])], mid, [centres[-1] + (centres[-1] - mid[-1])]]
    )


def _line(columns: dict, x: str, metric: str, values: np.ndarray, failed: np.ndarray) -> Figure:
    """Median of the metric against ``x``, with 10-90 % and 25-75 % bands; for
    ``formation_reached``, the share of cases that formed. Axes spanning more than two
    decades are logarithmic (symmetric-log for x when it includes 0)."""
    xs = _floats(columns[x])
    ux = np.unique(xs)
    quantiles = np.full((ux.size, 5), np.nan)
    share = np.full(ux.size, np.nan)
    for j, xv in enumerate(ux):
        ok = (xs == xv) & ~failed & np.isfinite(values)
        if np.any(ok):
            quantiles[j] = np.quantile(values[ok], [0.1, 0.25, 0.5, 0.75, 0.9])
            share[j] = float(np.mean(values[ok]))
    fig, ax = _figure()
    if metric == "formation_reached":
        ax.plot(ux, share, "o-", color="C2", label="share of completed cases that formed")
        ax.set_ylim(-0.05, 1.05)
    else:
        # a band is drawn (and in the legend) only where it has a width: one case per value
        # (nothing else varied) has none
        for (low, high), alpha, label in (((0, 4), 0.2, "10-90 %"), ((1, 3), 0.35, "25-75 %")):
            width = quantiles[:, high] - quantiles[:, low]
            if np.any(np.isfinite(width) & (width > 0)):
                ax.fill_between(
                    ux, quantiles[:, low], quantiles[:, high], alpha=alpha, color="C0", label=label
                )
        counted_cases = [int(np.sum((xs == xv) & ~failed & np.isfinite(values))) for xv in ux]
        single = max(counted_cases, default=0) <= 1
        ax.plot(
            ux,
            quantiles[:, 2],
            "o-",
            color="C0",
            label="value (one case each)" if single else "median",
        )
        finite = quantiles[np.isfinite(quantiles)]
        if finite.size and finite.min() > 0 and finite.max() / finite.min() > 100:
            ax.set_yscale("log")
    dead = [xv for xv in ux if np.all(failed[xs == xv])]
    if dead:
        ax.plot(dead, np.zeros(len(dead)), "kx", markersize=10, label="aborted or error")
    positive = ux[ux > 0]
    if positive.size >= 2 and positive.max() / positive.min() >= 50:
        if ux.min() > 0:
            ax.set_xscale("log")
        elif ux.min() == 0:
            ax.set_xscale("symlog", linthresh=float(positive.min()))
            ax.set_xlim(0.0, float(ux.max()) * 1.3)
    if ax.get_xscale() == "linear":
        _ticks_at_values(ax, "x", ux)
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(_metric_label(metric))
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def _scatter_map(
    columns: dict, x: str, y: str, metric: str, values: np.ndarray, failed: np.ndarray
) -> Figure:
    xs, ys = _floats(columns[x]), _floats(columns[y])
    fig, ax = _figure()
    formed = metric == "formation_reached"
    ok = ~failed
    points = ax.scatter(
        xs[ok],
        ys[ok],
        c=values[ok],
        cmap=SHARE_CMAP if formed else "viridis",
        vmin=0.0 if formed else None,
        vmax=1.0 if formed else None,
        s=18,
    )
    fig.colorbar(points, ax=ax, label="formed (1) or not (0)" if formed else _metric_label(metric))
    if np.any(failed):
        ax.plot(xs[failed], ys[failed], "kx", label="aborted or error")
        ax.legend(fontsize=8)
    ax.set_xlabel(axis_label(x))
    ax.set_ylabel(axis_label(y))
    ax.set_title("region of attraction (samples)" if formed else metric, fontsize=10)
    return fig


def _histogram(columns: dict, path: str, failed: np.ndarray) -> Figure:
    """The sampled values of ``path``, stacked: formed, not formed, aborted or error."""
    values = columns[path]
    reached = np.array([bool(r) for r in columns["formation_reached"]], dtype=bool)
    groups = [
        ("formed", reached & ~failed, GROUP_COLOURS[0]),
        ("not formed", ~reached & ~failed, GROUP_COLOURS[1]),
        ("aborted or error", failed, GROUP_COLOURS[2]),
    ]
    fig, ax = _figure()
    numbers = _floats(values) if all(isinstance(v, int | float) for v in values) else None
    if numbers is not None:
        ax.hist(
            [numbers[m] for _, m, _ in groups],
            bins=min(30, max(5, len(np.unique(numbers)))),
            stacked=True,
            label=[g[0] for g in groups],
            color=[g[2] for g in groups],
        )
    else:
        labels = sorted({str(v) for v in values})
        bottom = np.zeros(len(labels))
        for name, mask, colour in groups:
            counts = np.array(
                [
                    sum(1 for v, m in zip(values, mask, strict=True) if m and str(v) == lab)
                    for lab in labels
                ]
            )
            ax.bar(labels, counts, bottom=bottom, label=name, color=colour)
            bottom += counts
    ax.set_xlabel(axis_label(path))
    ax.set_ylabel("cases")
    ax.legend(fontsize=8)
    return fig


def _metric_histogram(metric: str, values: np.ndarray, failed: np.ndarray) -> Figure:
    fig, ax = _figure()
    ok = ~failed & np.isfinite(values)
    ax.hist(values[ok], bins=30, color="C0")
    ax.set_xlabel(_metric_label(metric))
    ax.set_ylabel("cases")
    ax.set_title(f"{int(np.count_nonzero(ok))} completed cases", fontsize=10)
    return fig
