"""examples/make_grid_formation.py: a command-line script with --help and a required output."""

from __future__ import annotations

import subprocess
import sys

import yaml
from paths import ROOT

from formcli.scenario import Scenario

SCRIPT = ROOT / "examples" / "make_grid_formation.py"


def _run(*args: object, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=60,
    )


def test_help_describes_the_arguments():
    result = _run("--help")
    assert result.returncode == 0, result.stderr
    for word in ("rows", "columns", "out", "standard output", "--duration"):
        assert word in result.stdout
    assert "Traceback" not in result.stdout + result.stderr


def test_without_arguments_it_writes_nothing_and_says_what_is_needed(tmp_path):
    result = _run(cwd=tmp_path)
    assert result.returncode == 2
    assert "required" in result.stderr and "Traceback" not in result.stderr
    assert not list(tmp_path.iterdir())


def test_bad_numbers_are_usage_errors(tmp_path):
    result = _run("two", 3, tmp_path / "x.yaml")
    assert result.returncode == 2 and "whole number" in result.stderr
    assert not list(tmp_path.iterdir())


def test_writes_a_valid_scenario_to_a_file_or_stdout(tmp_path):
    out = tmp_path / "grid6.yaml"
    assert _run(2, 3, out).returncode == 0
    scenario = Scenario.model_validate(yaml.safe_load(out.read_text()))
    assert len(scenario.robots) == 7
    again = _run(2, 3, out)
    assert again.returncode == 2 and "--force" in again.stderr
    printed = _run(2, 3, "-")
    assert printed.returncode == 0
    assert yaml.safe_load(printed.stdout) == yaml.safe_load(out.read_text())
