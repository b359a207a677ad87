"""examples/foxglove-layout.json: settings checked in the Lichtblick viewer, and
``formcli layout``, which generates it (``formcli/log/foxglove_layout.py``)."""

from __future__ import annotations

import json

from cli_helpers import assert_user_error, invoke
from paths import PAPER, ROOT, SCENARIOS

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


# ----------------------------------------------------------- formcli layout generates it


def test_the_example_is_the_layout_of_the_paper_scenario():
    """examples/foxglove-layout.json is `formcli layout scenarios/paper.yaml`, to the byte."""
    result = invoke("layout", PAPER)
    assert result.exit_code == 0, result.output
    assert result.stdout == (ROOT / "examples" / "foxglove-layout.json").read_text("utf-8")


def _topics(layout: dict) -> dict[str, list[str]]:
    return {
        key: [p["value"] for p in config["paths"]]
        for key, config in layout["configById"].items()
        if key.startswith("Plot!")
    }


def test_a_layout_names_every_robot_of_another_scenario_in_every_panel(tmp_path):
    """column6 (six robots, a chain): every plot has each robot (the formation error each
    follower), the 3D panel follows its root; the log gives the same layout as its file."""
    scenario = SCENARIOS / "column6.yaml"
    from formcli.scenario import load_scenario

    loaded, _ = load_scenario(scenario)
    names = [r.name for r in loaded.robots]
    followers = [f.name for f in loaded.formation.followers]
    layout = json.loads(invoke("layout", scenario).stdout)
    for key, topics in _topics(layout).items():
        robots = followers if key == "Plot!formation_error" else names
        assert [t.split("/")[2] for t in topics] == robots, key
    assert layout["configById"]["3D!formation"]["followTf"] == loaded.root
    assert set(_panels(layout["layout"])) == set(layout["configById"])
    log = tmp_path / "column6.mcap"
    assert invoke("run", scenario, "--out", log, "--steps", "3").exit_code == 0
    assert json.loads(invoke("layout", log).stdout) == layout


def _panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def test_layout_out_never_overwrites_without_force_nor_writes_through_a_link(tmp_path):
    out = tmp_path / "layout.json"
    assert invoke("layout", PAPER, "--out", out).exit_code == 0
    assert json.loads(out.read_text("utf-8")) == LAYOUT
    out.write_text("mine", encoding="utf-8")
    assert_user_error(invoke("layout", PAPER, "--out", out), "exists", "--force")
    assert out.read_text("utf-8") == "mine"
    assert invoke("layout", PAPER, "--out", out, "--force").exit_code == 0
    assert json.loads(out.read_text("utf-8")) == LAYOUT
    target = tmp_path / "elsewhere.json"
    target.write_text("kept", encoding="utf-8")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert_user_error(invoke("layout", PAPER, "--out", link, "--force"), "symbolic link")
    assert target.read_text("utf-8") == "kept"
    assert_user_error(
        invoke("layout", PAPER, "--out", tmp_path / "no" / "l.json"), "does not exist"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "elsewhere.json",
        "layout.json",
        "link.json",
    ]


def test_layout_of_a_bad_input_is_a_user_error(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robots: 3\n", encoding="utf-8")
    assert_user_error(invoke("layout", bad), str(bad))
    assert_user_error(invoke("layout", tmp_path / "none.mcap"), "none.mcap")
