"""Running the CLI in tests, and what a user error must look like."""

from __future__ import annotations

from typer.testing import CliRunner

from formcli.cli.main import app

runner = CliRunner()


def invoke(*args: object, env: dict[str, str] | None = None):
    """Run ``formcli ARGS...`` in-process (with environment variables ``env`` set); returns
    typer's ``Result``."""
    return runner.invoke(app, [str(a) for a in args], env=env)


def assert_user_error(result, *fragments: str) -> None:
    """Exit 2, no traceback, and every fragment in the message."""
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output
    for fragment in fragments:
        assert fragment in result.output, result.output
