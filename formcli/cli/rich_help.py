"""typer's rich help without importing markdown-it and pygments.

``typer.rich_utils`` (typer's rich help and error panels) imports ``rich.markdown``
(markdown-it, and pygments through ``rich.syntax``: about 25 ms) and ``rich.traceback``
(pygments again: about 4 ms) at its top, for every ``--help``. It uses ``Markdown`` only when
an app sets ``rich_markup_mode="markdown"`` (formcli's is typer's default, ``"rich"``) and
``Traceback`` only to print an uncaught exception; no typer setting skips those imports.

:func:`import_rich_utils` imports ``typer.rich_utils`` with those two names bound to
stand-ins: classes that import the real class on first use and hand every call and attribute
to it, so ``Markdown(text)`` is a real ``rich.markdown.Markdown`` and
``Traceback.from_exception(...)`` a real ``rich.traceback.Traceback``. Only while
``typer.rich_utils`` executes are ``rich.markdown`` and ``rich.traceback`` placeholder modules
in ``sys.modules``; they are removed right after, so any later ``import rich.markdown``
imports the real module. When ``typer.rich_utils`` (or either rich module) is already
imported, nothing is replaced. The help's text, layout and colours are typer's own:
``tests/cli/test_rich_help.py`` compares every command's help with the one typer prints when it
imports everything itself.
"""

from __future__ import annotations

import sys
import types
from importlib import import_module
from typing import Any

_DEFERRED = (("rich.markdown", "Markdown"), ("rich.traceback", "Traceback"))
"""(module, class) pairs ``typer.rich_utils`` imports at its top and needs only rarely."""


class _Deferred(type):
    """Metaclass of a stand-in for ``module.name``: calling the stand-in or reading one of
    its attributes imports ``module`` and goes to the real class."""

    _module: str

    def real(cls) -> type:
        return getattr(import_module(cls._module), cls.__name__)

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        return cls.real()(*args, **kwargs)

    def __getattr__(cls, name: str) -> Any:
        return getattr(cls.real(), name)


def stand_in(module: str, name: str) -> type:
    """A class named ``name`` that stands for ``module.name`` until it is used."""
    return _Deferred(name, (), {"_module": module, "__module__": __name__})


def import_rich_utils() -> None:
    """Import ``typer.rich_utils`` with ``rich.markdown.Markdown`` and
    ``rich.traceback.Traceback`` deferred to their first use (see the module's text)."""
    if "typer.rich_utils" in sys.modules:
        return
    placed: dict[str, types.ModuleType] = {}
    for module, name in _DEFERRED:
        if module not in sys.modules:
            placeholder = types.ModuleType(module, f"Stands for {module} while typer starts.")
            setattr(placeholder, name, stand_in(module, name))
            placed[module] = sys.modules[module] = placeholder
    try:
        import typer.rich_utils  # noqa: F401
    finally:
        for module, placeholder in placed.items():
            if sys.modules.get(module) is placeholder:
                del sys.modules[module]
