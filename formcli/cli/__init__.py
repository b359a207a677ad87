"""The ``formcli`` command: :mod:`.main` (the typer app: ``run``, ``validate``, ``inspect``,
``schema``, ...) and the modules of its other commands (:mod:`.compare`, :mod:`.plot`,
:mod:`.solvers`, :mod:`.sweep`), with :mod:`.rich_help` (typer's rich help without markdown-it
and pygments).

May import: every folder below it; only :mod:`formcli.golden`, :mod:`formcli.__main__` sit
above. A command imports what it needs when it runs: no module here imports numpy, numba,
pydantic or matplotlib at module level (``tests/test_startup.py``).
"""


def __getattr__(name: str) -> object:
    # formcli.cli was the module formcli.cli.main until issue 19: its names, for one release
    from formcli._moved import moved_attribute

    return moved_attribute(__name__, name, "formcli.cli.main")
