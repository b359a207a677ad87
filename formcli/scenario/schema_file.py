"""The scenario's JSON Schema, shipped as ``schema.json`` beside this module.

``formcli schema`` prints the file as it is, without importing pydantic or building the
models (about 0.15 s of its start-up). The file is made from the models by :func:`generate`;
``tests/scenario/test_schema_file.py`` regenerates it and fails when it differs, so a change
to a model must come with the regenerated file. Regenerate it (from the repository root)::

    python -m formcli.scenario.schema_file --write

and check it without pytest with ``python -m formcli.scenario.schema_file --check``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

SCHEMA_FILE = Path(__file__).with_name("schema.json")
"""The shipped schema (package data: ``[tool.setuptools.package-data]`` in pyproject.toml).
Read by path, not through ``importlib.resources`` (2-4 ms to import): formcli installs as
files, never as a zip."""

REGENERATE = "python -m formcli.scenario.schema_file --write"


def shipped() -> str:
    """The shipped schema's text: JSON indented by 2, ending with a newline."""
    return SCHEMA_FILE.read_text(encoding="utf-8")


def generate() -> str:
    """The schema made from the models now (imports pydantic and builds them), as
    :func:`shipped` stores it."""
    from formcli.scenario.models import Scenario

    return json.dumps(Scenario.model_json_schema(), indent=2) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``--write`` the generated schema to :data:`SCHEMA_FILE`, or ``--check`` it (exit 1
    when the shipped file differs, with the command that regenerates it)."""
    parser = argparse.ArgumentParser(
        prog="python -m formcli.scenario.schema_file", description=__doc__.splitlines()[0]
    )
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--write", action="store_true", help="regenerate schema.json")
    action.add_argument("--check", action="store_true", help="exit 1 if schema.json is stale")
    args = parser.parse_args(argv)
    text = generate()
    if args.write:
        SCHEMA_FILE.write_text(text, encoding="utf-8")
        print(f"wrote {SCHEMA_FILE}")
        return 0
    if not SCHEMA_FILE.exists() or shipped() != text:
        print(f"{SCHEMA_FILE} differs from the models; regenerate it: {REGENERATE}")
        return 1
    print(f"{SCHEMA_FILE} matches the models")
    return 0


if __name__ == "__main__":
    sys.exit(main())
