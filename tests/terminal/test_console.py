"""formcli.terminal.console: names and paths are printed as they are, never read as Rich markup or
emoji (issue 11, row 6): a scenario named "[/]" and a log path with "[/]" in it used to end
the run with a MarkupError, and `inspect` of that log crashed."""

from __future__ import annotations

import pytest
from cli_helpers import invoke
from paths import PAPER

from formcli.terminal.console import console, err_console, fail, progress_bar

HOSTILE = ["[/]", "[bold red]loud[/bold red]", ":smile:", "[link=http://x]y[/link]", "a\\[b"]


def _scenario(tmp_path, name: str):
    text = PAPER.read_text(encoding="utf-8").replace("name: paper", f"name: '{name}'", 1)
    path = tmp_path / "s.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("name", HOSTILE)
def test_run_inspect_plot_and_compare_print_names_as_they_are(tmp_path, name):
    scenario = _scenario(tmp_path, name)
    folder = tmp_path / f"d{name}"
    folder.mkdir(parents=True)
    log = folder / f"r{name.replace('/', '_')}.mcap"
    result = invoke("run", scenario, "--steps", "2", "--out", log)
    assert result.exit_code == 0, result.output
    assert f"{name} / sdn: 2 steps" in result.output
    assert f"log: {log}" in result.output.replace("\n", "")
    for args in (("inspect", log), ("plot", log, "--out", folder / "plots")):
        result = invoke(*args)
        assert result.exit_code == 0, result.output
    assert f"{name} / sdn" in invoke("inspect", log).output
    result = invoke("compare", scenario, "--solvers", "sdn", "--steps", "1")
    assert result.exit_code == 0, result.output
    assert f"{name}: same QPs as osqp" in result.output


def test_validate_error_quotes_markup_in_paths(tmp_path):
    path = tmp_path / "[/]missing:smile:.yaml"
    result = invoke("validate", path)
    assert result.exit_code == 2 and f"{path}: the file does not exist" in result.output


def test_the_consoles_and_the_progress_bar_do_not_read_markup(capsys):
    for target in (console, err_console):
        with target.capture() as captured:
            target.print("[/] [bold]x :smile:")
        assert captured.get() == "[/] [bold]x :smile:\n"
    assert fail("[/] unclosed [red").exit_code == 2
    assert "error: [/] unclosed [red" in capsys.readouterr().err
    with progress_bar() as progress:
        task = progress.add_task("[/] name", total=1)
        progress.advance(task)
        progress.refresh()  # renders the description: a MarkupError would be raised here


@pytest.mark.parametrize("columns", ["50", None])
def test_consoles_made_after_a_command_started_get_its_width(monkeypatch, columns):
    """The consoles are made at their first print (formcli/terminal/console.py), after the command's
    ``fit_width``: they take ``COLUMNS``, or 160 characters on a pipe, as made ones do."""
    import formcli.terminal.console as module

    monkeypatch.setattr(module, "_made", {})  # as in a fresh process: none made yet
    result = invoke("solvers", env={"COLUMNS": columns})
    assert result.exit_code == 0, result.output
    assert module._made["console"].width == (50 if columns else 160)
    assert module._made["err_console"].width == (50 if columns else 160)
    widths = {len(line) for line in result.output.splitlines() if line.strip()}
    assert max(widths) <= (50 if columns else 160)
