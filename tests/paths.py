"""Paths of shipped files the tests use."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PAPER = SCENARIOS / "paper.yaml"


def load_script(relative: str):
    """The module of the shipped script at ``ROOT / relative`` (a benchmark or an example),
    imported from its file: scripts are not part of the package."""
    import importlib.util

    path = ROOT / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
