"""The wheel's layout: ``solvers/`` installs as ``formcli.solvers``, nothing else at top level.

PyPI has an unrelated package named ``solvers``; a top-level ``solvers`` in formcli's wheel
would overwrite it (or be overwritten). ``pyproject.toml`` lists every package explicitly
(setuptools cannot discover a mapped one), so this also checks that the list is complete.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from paths import ROOT

tomllib = pytest.importorskip("tomllib")  # Python >= 3.11


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _package_folders(top: Path, name: str) -> set[str]:
    """Dotted names of ``top`` and every folder below it with an ``__init__.py``."""
    found = {name}
    for init in top.rglob("__init__.py"):
        if "__pycache__" in init.parts:
            continue
        relative = init.parent.relative_to(top).parts
        if relative:
            found.add(".".join((name, *relative)))
    return found


def test_solvers_install_as_formcli_solvers_and_nothing_else_is_top_level():
    config = _setuptools()
    packages = set(config["packages"])
    assert {p.split(".")[0] for p in packages} == {"formcli"}
    assert config["package-dir"] == {"formcli.solvers": "solvers"}
    expected = _package_folders(ROOT / "formcli", "formcli") | _package_folders(
        ROOT / "solvers", "formcli.solvers"
    )
    assert packages == expected, f"pyproject.toml packages: missing {expected - packages}"


def test_the_api_imports_from_formcli_solvers():
    from formcli.solvers import QP, available_solvers, get_solver

    assert "sdn" in available_solvers()
    assert callable(get_solver) and QP is not None


def test_every_data_file_of_the_packages_is_in_the_wheel():
    """A file the code reads at run time (``formcli/scenario/schema.json``, printed by
    ``formcli schema``) ships only when ``[tool.setuptools.package-data]`` names it."""
    config = _setuptools()
    listed = config["package-data"]
    dirs = {
        name: ROOT / config["package-dir"].get(name, name.replace(".", "/"))
        for name in config["packages"]
    }
    missing = []
    for name, folder in dirs.items():
        for path in folder.iterdir():
            if path.is_file() and path.suffix not in (".py", ".pyc"):
                if name == "formcli" and path.name.startswith("_aot"):
                    continue  # the kernels' extension: setup.py's build makes it
                if not any(path.match(pattern) for pattern in listed.get(name, [])):
                    missing.append(f"{name}: {path.name}")
    assert not missing, f"not in pyproject.toml package-data: {missing}"
    assert "schema.json" in listed["formcli.scenario"]
