"""Shared fixtures: a short version of the paper scenario, and the CLI runner; the property
tests' hypothesis profiles."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import settings
from paths import PAPER

# The property tests draw the same examples on every run and machine, so that CI cannot fail
# on an example no earlier run drew; `pytest --hypothesis-profile=explore` draws new ones.
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")


@pytest.fixture
def paper_data() -> dict:
    """The paper scenario as a plain dict, to be modified by a test."""
    return yaml.safe_load(PAPER.read_text())


@pytest.fixture
def write_scenario(tmp_path: Path):
    """Write a scenario dict (or raw text) to a YAML file under tmp_path; returns its path."""

    def write(data: dict | str, name: str = "scenario.yaml") -> Path:
        path = tmp_path / name
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
        return path

    return write
