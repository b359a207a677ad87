"""Plugins "installed" for a test: entry points the solver registry finds, without pip."""

from __future__ import annotations

import importlib
import importlib.metadata
from pathlib import Path

import formcli.solvers.registry as registry
import pytest


def install(
    monkeypatch: pytest.MonkeyPatch,
    points: list[tuple[str, str]],
    modules: dict[str, str] | None = None,
    folder: Path | None = None,
) -> None:
    """Make the registry see the entry points ``(name, "module:attribute")`` of ``points``
    (and only those) in the group ``formcli.solvers``; ``modules`` (name -> source) are
    written to ``folder`` and put on ``sys.path`` (the test removes them from
    ``sys.modules``)."""
    if modules:
        assert folder is not None
        for module, text in modules.items():
            (folder / f"{module}.py").write_text(text)
        monkeypatch.syspath_prepend(str(folder))
        importlib.invalidate_caches()
    fake = [
        importlib.metadata.EntryPoint(name, value, registry.ENTRY_POINT_GROUP)
        for name, value in points
    ]
    real = registry.entry_points
    monkeypatch.setattr(
        registry,
        "entry_points",
        lambda group: fake if group == registry.ENTRY_POINT_GROUP else real(group=group),
    )
