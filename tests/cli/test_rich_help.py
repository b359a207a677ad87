"""Tests of formcli.cli.rich_help: typer's help without markdown-it and pygments looks the same.

The help of every command is rendered twice, each in a fresh interpreter: once as formcli
runs (``typer.rich_utils`` imported by :func:`import_rich_utils`, ``Markdown`` and
``Traceback`` deferred), once with ``typer.rich_utils`` imported by typer's own import first
(so nothing is deferred). Both must be the same text, at 80 and 200 columns, with and
without colour. The same probe renders a markdown-mode app's help and an exception's
traceback, which do use the deferred classes.
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from paths import ROOT
from probes import run_probe

from formcli.cli.rich_help import stand_in

# argv: out.json, "real" | "deferred". Renders every help through typer's CliRunner.
_PROBE = """
import json, os, sys
out, mode = sys.argv[1:]
if mode == "real":
    import typer.rich_utils  # typer imports markdown and traceback itself
import typer
from typer.testing import CliRunner
from formcli.cli.main import app

heavy = ("rich.markdown", "rich.traceback", "markdown_it", "pygments")
runner = CliRunner()
commands = [[]] + [[name] for name in ("run", "validate", "inspect", "plot", "compare",
                                       "solvers", "schema", "sweep", "check-solver")]
helps = {}
for columns in ("80", "200"):
    for args in commands:
        result = runner.invoke(app, [*args, "--help"], env={"COLUMNS": columns})
        helps[" ".join([columns, *args])] = [result.exit_code, result.output]
loaded_by_help = sorted(name for name in heavy if name in sys.modules)

md = typer.Typer(rich_markup_mode="markdown")

@md.command()
def shout(loud: bool = typer.Option(False, help="**Very** loud.")) -> None:
    '''Say it in *markdown*:

    * one `item`
    * [a link](https://example.org)
    '''

helps["markdown app"] = [0, runner.invoke(md, ["--help"], env={"COLUMNS": "80"}).output]

import typer.rich_utils as rich_utils
from rich.console import Console
from typer.models import DeveloperExceptionConfig

try:
    {}["missing"]
except KeyError as exc:
    config = DeveloperExceptionConfig(pretty_exceptions_show_locals=False)  # no addresses
    shown = rich_utils.get_traceback(exc, config, [])
console = Console(width=80, record=True, force_terminal=False, file=open(os.devnull, "w"))
console.print(shown)
helps["traceback"] = [0, console.export_text()]
with open(out, "w") as f:
    json.dump({"helps": helps, "loaded_by_help": loaded_by_help}, f)
"""


# rich numbers each terminal hyperlink (OSC 8) at random
_LINK_ID = re.compile(r"\x1b\]8;id=\d+;")


def _render(tmp_path, mode: str, color: bool) -> dict:
    # no COLUMNS, TERMINAL_WIDTH or colour setting from the environment the tests run in
    env = {"PATH": "/usr/bin:/bin", **({"FORCE_COLOR": "1"} if color else {})}
    report = run_probe(_PROBE, tmp_path / f"{mode}-{color}.json", mode, env=env)
    for key, (code, text) in report["helps"].items():
        report["helps"][key] = [code, _LINK_ID.sub("\x1b]8;id=N;", text)]
    return report


@pytest.mark.parametrize("color", [False, True], ids=["plain", "colour"])
def test_every_help_is_typers_own(tmp_path, color):
    deferred = _render(tmp_path, "deferred", color)
    real = _render(tmp_path, "real", color)
    # the comparison means something: one side imported markdown's stack, the other did not
    assert deferred["loaded_by_help"] == []
    assert set(real["loaded_by_help"]) == {
        "rich.markdown",
        "rich.traceback",
        "markdown_it",
        "pygments",
    }
    assert deferred["helps"].keys() == real["helps"].keys()
    for key, (code, text) in real["helps"].items():
        assert code == 0, text
        assert deferred["helps"][key] == [code, text], f"help of {key!r} differs"
    if color:
        assert "\x1b[" in real["helps"]["80"][1]  # the colours were compared too
    assert "•" in real["helps"]["markdown app"][1]  # the list rendered as markdown
    assert "KeyError" in real["helps"]["traceback"][1]


def test_a_stand_in_makes_and_is_read_as_the_real_class():
    from rich.markdown import Markdown
    from rich.text import Text
    from rich.traceback import Traceback

    deferred = stand_in("rich.markdown", "Markdown")
    made = deferred("*text*", style="dim")
    assert type(made) is Markdown and made.markup == "*text*"
    assert deferred.real() is Markdown
    assert (deferred | Text).__args__ == (deferred, Text)  # typer's annotations still build
    assert stand_in("rich.traceback", "Traceback").from_exception == Traceback.from_exception


def test_import_leaves_no_placeholder_module(tmp_path):
    code = (
        "import sys; from formcli.cli.rich_help import import_rich_utils; import_rich_utils()\n"
        "assert 'typer.rich_utils' in sys.modules\n"
        "assert 'rich.markdown' not in sys.modules and 'rich.traceback' not in sys.modules\n"
        "import rich.markdown, rich.traceback\n"
        "assert rich.markdown.__file__ and rich.traceback.__file__\n"
        "from rich.markdown import Markdown; assert Markdown.__module__ == 'rich.markdown'\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
