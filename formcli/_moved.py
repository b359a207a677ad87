"""The modules that moved into folders (issue 19), importable by their old names for one
release: ``import formcli.closed_loop`` gives :mod:`formcli.loop.closed_loop` itself, with a
``DeprecationWarning`` that names the new place.

One finder serves every old name. It is first in ``sys.meta_path``, so that an old package's
submodule (``formcli.log_encoders.scene``) is the new module too, not a second copy found
through the new package's ``__path__``; it answers nothing but the old names (a dictionary
look-up of the name's first part), and ``import formcli`` loads this table alone (no module
is imported before its old name is asked for).
"""

from __future__ import annotations

import importlib
import sys
import warnings
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from importlib.machinery import ModuleSpec
    from types import ModuleType

#: Old name -> new name, both under ``formcli.`` (a module folded into another gives the one
#: that holds its names now; a module's submodules follow it: ``log_encoders.scene``). The
#: old modules ``formcli.cli`` and ``formcli.compare`` are packages now: their names are
#: forwarded by the packages' ``__getattr__`` (:func:`moved_attribute`).
MOVED = {
    "angles": "records",
    "aot": "compiled.aot",
    "aot_build": "compiled.build",
    "cli_checks": "scenario.checks",
    "closed_loop": "loop.closed_loop",
    "compare_command": "cli.compare",
    "compare_reference": "compare.reference",
    "console": "terminal.console",
    "formation": "model.formation",
    "formation_types": "model",
    "kernels": "terminal.warmup",
    "limits": "scenario.limits",
    "live": "log.live",
    "log_encoders": "log.encoders",
    "log_epoch": "log.epoch",
    "log_files": "log.files",
    "log_mcap": "log.mcap",
    "log_reader": "log.reader",
    "log_schema": "log.schema",
    "log_topics": "log.topics",
    "log_writer": "log.writer",
    "mpc": "model.mpc",
    "outputs": "terminal.console",
    "perturbations": "loop.perturbations",
    "plot": "log.plot",
    "plot_command": "cli.plot",
    "problem_size": "scenario.problem_size",
    "recording": "log.recording",
    "rich_help": "cli.rich_help",
    "robot": "model.robot",
    "rollout": "model.rollout",
    "run_info": "log.run_info",
    "signals": "terminal.signals",
    "solvers_command": "cli.solvers",
    "strict_types": "scenario.trajectory",
    "sweep.command": "cli.sweep",
    "sweep.layout": "sweep",
    "tables": "terminal.tables",
    "text_input": "scenario.text_input",
    "trajectory": "scenario.trajectory",
    "wording": "errors",
    "yaml_positions": "scenario.yaml_positions",
}


_FIRST_PARTS = {old.split(".")[0] for old in MOVED}


def new_name(old: str) -> str | None:
    """The module that ``old`` (a full name, ``formcli.log_reader``) is now; None when it did
    not move."""
    name = old.removeprefix("formcli.")
    parts = name.split(".")
    if parts[0] not in _FIRST_PARTS:
        return None
    for end in range(len(parts), 0, -1):  # the longest entry (log_encoders.scene: its package)
        moved = ".".join(parts[:end])
        if moved in MOVED:
            return ".".join(["formcli", MOVED[moved], *parts[end:]])
    return None


# Plain classes, not importlib.abc's (which imports importlib.resources): ``import formcli``
# loads nothing for the old names until one is asked for.
class _MovedLoader:
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.new}; the old name goes away in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(self.new)

    def exec_module(self, module: ModuleType) -> None:
        pass  # the new module is imported already


class MovedFinder:
    """Finds a moved module's old name (and only those)."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> ModuleSpec | None:
        if not fullname.startswith("formcli."):
            return None
        new = new_name(fullname)
        if new is None:
            return None
        from importlib.machinery import ModuleSpec

        return ModuleSpec(fullname, _MovedLoader(new))


def install() -> None:
    """Put the finder first in ``sys.meta_path`` (once)."""
    if not any(isinstance(finder, MovedFinder) for finder in sys.meta_path):
        sys.meta_path.insert(0, MovedFinder())


def moved_attribute(package: str, name: str, module: str) -> object:
    """``name`` of ``module``, asked of ``package`` (which was that module until issue 19),
    with a ``DeprecationWarning``; AttributeError for a submodule of ``package`` (so that
    Python imports it) or a name ``module`` does not have."""
    import importlib.util

    if name.startswith("__") or importlib.util.find_spec(f"{package}.{name}") is not None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    target = importlib.import_module(module)
    if not hasattr(target, name):
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    warnings.warn(
        f"{package}.{name} moved to {module}.{name}; the old place goes away in the next release",
        DeprecationWarning,
        stacklevel=3,
    )
    return getattr(target, name)
