"""formcli.terminal.console: names and paths are printed as they are, never read as Rich markup or
emoji (issue 11, row 6): a scenario named "[/]" and a log path with "[/]" in it used to end
the run with a MarkupError, and `inspect` of that log crashed."""

from __future__ import annotations

import json

import pytest
from cli_helpers import assert_user_error, invoke
from paths import PAPER

from formcli.terminal.console import console, err_console, fail, printable, progress_bar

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


# ------------------------------------- control characters and encodings (issue 24)

CONTROL_NAMES = {
    "ansi": ("pa\x1b[2Jper", "pa\\x1b[2Jper"),  # clears the screen
    "newline": ("paper\nerror: fake", "paper\\nerror: fake"),  # forges an error line
    "c1": ("pa\x9b2Jper", "pa\\x9b2Jper"),  # CSI as one C1 character
}


def _named(tmp_path, name: str):
    # JSON's escapes are YAML's (double-quoted): the characters reach the model as they are
    text = PAPER.read_text(encoding="utf-8").replace("name: paper", f"name: {json.dumps(name)}", 1)
    path = tmp_path / "s.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_printable_escapes_control_characters_and_surrogates_only():
    from formcli.terminal.console import printable

    for name, shown in CONTROL_NAMES.values():
        assert printable(name) == shown
    assert printable("pa\ud800per") == "pa\\ud800per"
    assert printable("é ü 中 N·m a-b_c.d [/]") == "é ü 中 N·m a-b_c.d [/]"
    assert printable("x\u2028y\tz\r") == "x\\u2028y\\tz\\r"


@pytest.mark.parametrize("case", sorted(CONTROL_NAMES))
def test_control_characters_in_a_name_are_shown_escaped(tmp_path, case):
    name, shown = CONTROL_NAMES[case]
    scenario = _named(tmp_path, name)
    validated = invoke("validate", scenario)
    assert validated.exit_code == 0, validated.output
    log = tmp_path / "r.mcap"
    ran = invoke("run", scenario, "--steps", "2", "--out", log)
    inspected = invoke("inspect", log)
    for result in (validated, ran, inspected):
        assert result.exit_code == 0, result.output
        assert shown in result.output
        assert "\x1b[2J" not in result.output and "\x9b" not in result.output
        assert not any(line.startswith("error: fake") for line in result.output.splitlines())


@pytest.mark.parametrize("case", sorted(CONTROL_NAMES))
def test_control_characters_in_a_path_are_shown_escaped(tmp_path, case):
    """Issue 24: a file or directory name with an ANSI escape or a newline, quoted in an
    error (a missing scenario, a scenario's problems, a missing output directory, a file
    that is not a log) or in a success line (``layout --out``), cleared the screen or forged
    an ``error:`` line. Each is escaped now; a scenario's several problems keep their lines."""
    name, shown = CONTROL_NAMES[case]
    bad = tmp_path / f"{name}.yaml"
    bad.write_text("robots: []\nmpc: {horizon: -1}\n", encoding="utf-8")
    not_a_log = tmp_path / f"{name}.mcap"
    not_a_log.write_text("not a log", encoding="utf-8")
    results = {
        "missing scenario": invoke("validate", tmp_path / f"{name}-missing.yaml"),
        "problems": invoke("validate", bad),
        "missing --out directory": invoke(
            "run", PAPER, "--steps", "1", "--out", tmp_path / name / "r.mcap"
        ),
        "not a log": invoke("inspect", not_a_log),
        "layout written": invoke("layout", PAPER, "--out", tmp_path / f"{name}.json"),
    }
    for what, result in results.items():
        assert result.exit_code == (0 if what == "layout written" else 2), (what, result.output)
        assert shown in result.output, (what, result.output)
        assert "\x1b[2J" not in result.output and "\x9b" not in result.output, what
        lines = result.output.splitlines()
        assert not any(line.startswith("error: fake") for line in lines), (what, lines)
    problems = results["problems"].output.splitlines()
    assert "problems:" in problems[0] and len(problems) >= 3, problems
    assert all(line.startswith(f"  {printable(bad)}") for line in problems[1:]), problems


def test_a_lone_surrogate_in_a_name_is_refused_and_shown_escaped(tmp_path):
    scenario = _named(tmp_path, "pa\ud800per")
    result = invoke("validate", scenario)
    assert_user_error(result, "name: holds a lone surrogate ('\\ud800' at character 2)")


def _formcli(*args: str, env: dict | None = None, **kwargs):
    import os
    import subprocess
    import sys

    kwargs.setdefault("capture_output", True)
    return subprocess.run(
        [sys.executable, "-m", "formcli", *args],
        text=True,
        errors="replace",
        env={**os.environ, **(env or {})},
        timeout=300,
        **kwargs,
    )


def test_an_ascii_terminal_gets_escapes_not_a_traceback(tmp_path):
    log = tmp_path / "r.mcap"
    ran = _formcli(
        "run", str(PAPER), "--steps", "2", "--out", str(log), env={"PYTHONIOENCODING": "ascii"}
    )
    assert ran.returncode == 0, ran.stderr
    assert "Traceback" not in ran.stderr + ran.stdout and "UnicodeEncodeError" not in ran.stderr
    assert "N\\xb7m" in ran.stdout  # (the torque columns: N·m, escaped)
    inspected = _formcli("inspect", str(log), env={"PYTHONIOENCODING": "ascii"})
    assert inspected.returncode == 0 and "Traceback" not in inspected.stderr


@pytest.mark.parametrize("command", [["validate", str(PAPER)], ["solvers"]])
def test_a_full_standard_output_is_one_error_line(command):
    import os
    import subprocess

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    with open("/dev/full", "w") as full:
        result = _formcli(*command, stdout=full, stderr=subprocess.PIPE, capture_output=False)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "Exception ignored" not in result.stderr
    assert result.stderr.strip() == (
        "error: cannot write the output to standard output (No space left on device); what "
        "was not written is lost"
    )
