"""Tests of formcli.scenario.schema_file: the shipped ``schema.json`` is the models' schema,
and ``formcli schema`` prints it byte for byte.

When a model changes (a field, a description, a default) or pydantic writes schemas
differently, the first test fails until the file is regenerated:
``python -m formcli.scenario.schema_file --write``.
"""

from __future__ import annotations

import json

import pytest
from cli_helpers import invoke

from formcli.scenario import Scenario, schema_file


def test_shipped_schema_is_the_models_schema_now():
    assert schema_file.shipped() == schema_file.generate(), (
        f"formcli/scenario/schema.json is stale: {schema_file.REGENERATE}"
    )


def test_generate_is_the_models_json_schema_indented_by_two():
    assert json.loads(schema_file.generate()) == Scenario.model_json_schema()
    assert schema_file.generate().endswith("}\n")


def test_formcli_schema_prints_the_shipped_file_as_it_is():
    result = invoke("schema")
    assert result.exit_code == 0, result.output
    assert result.stdout_bytes == schema_file.SCHEMA_FILE.read_bytes()


@pytest.fixture
def schema_in(tmp_path, monkeypatch):
    """``SCHEMA_FILE`` moved into ``tmp_path`` (the shipped file is never written)."""
    path = tmp_path / "schema.json"
    monkeypatch.setattr(schema_file, "SCHEMA_FILE", path)
    return path


def test_check_fails_on_a_stale_or_missing_file_and_names_the_fix(schema_in, capsys):
    assert schema_file.main(["--check"]) == 1  # missing
    schema_in.write_text(schema_file.generate().replace('"Scenario"', '"Old"', 1))
    assert schema_file.main(["--check"]) == 1
    assert schema_file.REGENERATE in capsys.readouterr().out


def test_write_regenerates_the_file_and_check_then_passes(schema_in):
    schema_in.write_text("{}\n")
    assert schema_file.main(["--write"]) == 0
    assert schema_in.read_text() == schema_file.generate()
    assert schema_file.main(["--check"]) == 0


def test_one_action_is_required():
    with pytest.raises(SystemExit) as stop:
        schema_file.main([])
    assert stop.value.code == 2
