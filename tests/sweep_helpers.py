"""Sweep files over a short paper scenario, shared by the sweep tests."""

from __future__ import annotations

import json
from pathlib import Path

import yaml
from cli_helpers import invoke
from paths import PAPER

SHORT_S = 4.0  # s: 80 steps, longer than the verdict's default hold of 2 s


def short_paper(directory: Path, **changes: object) -> Path:
    """The paper scenario cut to ``SHORT_S`` seconds, written as ``DIR/base.yaml``."""
    data = yaml.safe_load(PAPER.read_text())
    data["simulation"]["duration"] = SHORT_S
    data.update(changes)
    path = directory / "base.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def tight_torques() -> dict:
    """The paper's mpc section with torque limits of +-0.12 N·m, which bind at the start: an
    SDN limited to ``max_iter: 1`` then stops short of a QP within the first steps and the
    run aborts."""
    mpc = yaml.safe_load(PAPER.read_text())["mpc"]
    mpc["torque_limits"] = {"min": [-0.12, -0.12], "max": [0.12, 0.12]}
    return mpc


def write_sweep(
    directory: Path, body: dict, file: str = "sweep-file.yaml", **changes: object
) -> Path:
    """``DIR/FILE`` over ``short_paper`` (with ``changes``); ``body`` is the rest of the
    sweep file."""
    short_paper(directory, **changes)
    path = directory / file
    path.write_text(yaml.safe_dump({"scenario": "base.yaml", **body}, sort_keys=False))
    return path


def direct_figures(directory: Path, scenario_text: str, name: str) -> dict:
    """``formcli run`` on a scenario then ``formcli inspect --json`` of its log."""
    scenario = directory / f"{name}.yaml"
    scenario.write_text(scenario_text)
    log = directory / f"{name}.mcap"
    result = invoke("run", scenario, "--out", log)
    assert result.exit_code in (0, 3), result.output
    summary = invoke("inspect", log, "--json")
    assert summary.exit_code == 0, summary.output
    return json.loads(summary.output)


def finished_sweep(directory: Path, body: dict | None = None) -> tuple[Path, Path]:
    """``(sweep file, DIR)``: every case of ``body`` (default: two horizons) in DIR/results."""
    from formcli.sweep import SWEEP_COPY
    from formcli.sweep.case import run_case
    from formcli.sweep.results import ResultsWriter, make_row, schema
    from formcli.sweep.spec import read_sweep

    sweep_file = write_sweep(directory, body or {"grid": {"mpc.horizon": [20, 40]}})
    sweep = read_sweep(sweep_file)
    out = directory / "out"
    out.mkdir()
    (out / SWEEP_COPY).write_text(sweep.text)
    kinds = schema(sweep)
    writer = ResultsWriter(out, kinds)
    for case in sweep.cases:
        writer.add(make_row(sweep, case.index, run_case(case.index, sweep.case_text(case)), kinds))
    writer.close()
    return sweep_file, out
