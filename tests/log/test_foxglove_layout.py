"""examples/foxglove-layout.json: settings checked in the Lichtblick viewer (see README)."""

from __future__ import annotations

import json

from paths import ROOT

LAYOUT = json.loads((ROOT / "examples" / "foxglove-layout.json").read_text())


def _plots() -> dict[str, dict]:
    return {k: v for k, v in LAYOUT["configById"].items() if k.startswith("Plot!")}


def test_plot_series_are_thin_lines_with_a_legend_beside_the_data():
    # the viewer draws a darker dot of radius 1.2 x lineSize at every sample that fits the
    # panel's width: at the default size 1 dense series look black, at 0.8 they read as lines
    for name, config in _plots().items():
        assert config["legendDisplay"] in ("left", "top"), name  # not floating over the data
        for series in config["paths"]:
            assert series.get("showLine", True), (name, series["value"])
            assert series["lineSize"] <= 0.8, (name, series["value"])


def test_the_3d_panel_draws_no_line_from_the_world_origin_to_each_frame():
    three_d = LAYOUT["configById"]["3D!formation"]
    assert three_d["scene"]["transforms"]["lineWidth"] == 0
