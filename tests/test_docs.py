"""The documentation stands alone: every relative link of README.md and docs/*.md resolves to
a file of the repository (and a heading, for ``#anchor`` links), and nothing refers to the
developers' folder outside the repository."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from paths import ROOT

FENCE = re.compile(r"^(```|~~~).*?^\1", re.DOTALL | re.MULTILINE)
INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_DEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+\"[^\"]*\")?\s*$", re.MULTILINE)
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.MULTILINE)
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.IGNORECASE)  # https:, mailto:, ...
# Spelled in two parts so that this file does not contain what it looks for.
OUTSIDE = ("../" + "shared", "/work/" + "shared")


def _documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _links(text: str) -> list[str]:
    text = FENCE.sub("", text)
    return INLINE_LINK.findall(text) + REFERENCE_DEF.findall(text)


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, markup and punctuation dropped, spaces ->
    hyphens."""
    heading = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    heading = heading.replace("`", "").replace("*", "").strip().lower()
    heading = re.sub(r"[^\w\- ]", "", heading)
    return heading.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    anchors: set[str] = set()
    for heading in HEADING.findall(text):
        slug = _slug(heading)
        n = 1
        unique = slug
        while unique in anchors:  # GitHub numbers repeated headings: slug-1, slug-2, ...
            unique = f"{slug}-{n}"
            n += 1
        anchors.add(unique)
    return anchors


def _broken(document: Path) -> list[str]:
    problems = []
    for target in _links(document.read_text(encoding="utf-8")):
        if EXTERNAL.match(target):
            continue
        path_part, _, anchor = target.partition("#")
        resolved = (document.parent / path_part).resolve() if path_part else document
        where = f"{document.relative_to(ROOT)}: link {target!r}"
        if not resolved.is_relative_to(ROOT.resolve()):
            problems.append(f"{where} leaves the repository")
        elif not resolved.exists():
            problems.append(f"{where}: {resolved.relative_to(ROOT.resolve())} does not exist")
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            problems.append(f"{where}: no heading with anchor #{anchor} in {resolved.name}")
    return problems


@pytest.mark.parametrize("document", _documents(), ids=lambda p: p.name)
def test_every_relative_link_resolves(document: Path) -> None:
    assert _broken(document) == []


def test_the_link_check_catches_broken_links(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    docs.mkdir()
    page = docs / "PAGE.md"
    page.write_text(
        "# Title\n\n## 2. A section\n\n[ok](PAGE.md#2-a-section) [web](https://mcap.dev)\n"
        "[gone](MISSING.md) [anchor](#no-such-heading) ![img](../figures/none.png)\n"
        "```\n[in code](not/checked.md)\n```\n",
        encoding="utf-8",
    )
    links = _links(page.read_text(encoding="utf-8"))
    assert links == [
        "PAGE.md#2-a-section",
        "https://mcap.dev",
        "MISSING.md",
        "#no-such-heading",
        "../figures/none.png",
    ]
    assert _slug("2. The MPC quadratic program") == "2-the-mpc-quadratic-program"
    assert _slug("`formcli schema` and [links](x.md)") == "formcli-schema-and-links"
    assert "2-a-section" in _anchors(page)


def _repository_files() -> list[Path]:
    try:
        listed = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: walk the tree
        skip = {".git", ".venv", ".venv-test", "__pycache__", ".pytest_cache", ".ruff_cache"}
        return [
            p for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.relative_to(ROOT).parts)
        ]
    return [ROOT / name for name in listed if (ROOT / name).is_file()]


def test_nothing_refers_outside_the_repository() -> None:
    offenders = []
    for path in _repository_files():
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary files (figures, logs)
        for number, line in enumerate(text.splitlines(), 1):
            if any(outside in line for outside in OUTSIDE):
                offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert offenders == []


def test_the_scenario_examples_of_the_docs_are_valid(tmp_path: Path) -> None:
    from formcli.scenario import read_scenario

    text = (ROOT / "docs" / "SCENARIOS.md").read_text(encoding="utf-8")
    examples = re.findall(r"^```yaml\n(.*?)^```", text, re.DOTALL | re.MULTILINE)
    assert examples
    for i, example in enumerate(examples):
        path = tmp_path / f"example{i}.yaml"
        path.write_text(example, encoding="utf-8")
        read_scenario(path, check_solvers=True)  # raises ScenarioError with every problem


# ------------------------------------------------------------------- the README (issue 23)

README = (ROOT / "README.md").read_text(encoding="utf-8")


def _section(title: str) -> str:
    """The README's section under ``## title``, up to the next ``## `` heading."""
    match = re.search(
        rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", README, re.DOTALL | re.MULTILINE
    )
    assert match, title
    return match.group(1)


def test_the_readme_is_short_and_starts_with_what_formcli_does():
    lines = README.splitlines()
    assert len(lines) < 200
    first = README.index("## ")
    assert "formcli" in README[:first] and "formations" in README[:first]
    assert re.search(r"!\[[^\]]*\]\(docs/figures/[^)]+\.png\)", README[:first])  # a picture
    assert README.index("## Set-up") < README.index("## Your first scenario")
    assert "## Gallery" in README  # the place other pages' pictures and tables are linked from


def test_the_readme_test_command_is_what_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1]
    commands = re.findall(r"^python3 -m venv .*$", _section("Set-up"), re.MULTILINE)
    assert len(commands) == 2 and commands[1] == ci
    assert commands[0].startswith("python3 -m venv .venv && .venv/bin/pip install .")
    assert ".venv/bin/formcli" in commands[0]  # no bare formcli before anything is activated
    assert "source .venv/bin/activate" in _section("Set-up")


def test_the_first_scenario_is_short_valid_and_forms(tmp_path):
    """At most 25 lines, with a sketch of the slot angles; the scenario is valid and its
    formation is reached, well before the end (not within rounding of the verdict)."""
    section = _section("Your first scenario")
    assert len(section.strip().splitlines()) <= 25
    assert "```text" in section and "45 deg" in section and "135 deg" in section
    (example,) = re.findall(r"^```yaml\n(.*?)^```", section, re.DOTALL | re.MULTILINE)
    path = tmp_path / "first.yaml"
    path.write_text(example, encoding="utf-8")
    from formcli.api import run

    result = run(path)
    verdict = result.verdict
    assert verdict.reached
    latest = max(f.settled_at_s for f in verdict.robots.values())
    assert latest < result.time[-1] - 2 * verdict.tolerance.hold_s
    # the settle time the README quotes, to within a few steps (a step either way is rounding:
    # the error crosses the tolerance there)
    (quoted,) = re.findall(r"from t = ([0-9.]+) s to the end", " ".join(section.split()))
    assert abs(float(quoted) - latest) <= 0.5
