"""``formcli solvers``: every registered solver, its availability, version and warm start."""

from dataclasses import asdict
from typing import Annotated

import typer

from formcli.terminal.console import warn


def solvers_command(
    as_json: Annotated[bool, typer.Option("--json", help="Print the list as JSON.")] = False,
    import_backends: Annotated[
        bool,
        typer.Option(
            "--import",
            help="Import every backend to check that it loads (slow); by default the built-in "
            "ones are checked as installed, without importing them.",
        ),
    ] = False,
) -> None:
    """List the registered QP solvers (built in, qpsolvers backends, plugins)."""
    from formcli.solvers.registry import solver_listing  # (entry points: not for --help)

    infos, ignored = solver_listing(import_backends)
    for warning in ignored:  # on stderr: the JSON on stdout stays as it is
        warn(warning)
    if as_json:
        import json

        typer.echo(json.dumps({"solvers": [asdict(info) for info in infos]}, indent=2))
        return
    from rich.table import Table  # (rich.console and its tables: not for --json)
    from rich.text import Text

    from formcli.solvers.registry import BACKENDS_EXTRA, short_note
    from formcli.terminal.console import console

    table = Table(title="QP solvers (use with --solver NAME or compare --solvers A,B)")
    for column in ("name", "source", "available", "version", "warm start", "note"):
        table.add_column(column, no_wrap=column != "note")
    extra = False
    for info in infos:  # plain Text: names and reasons come from plugins, never markup
        warm = "?" if info.warm_start is None else ("yes" if info.warm_start else "no")
        note = ""
        if not info.available:
            # a built-in's note is short (the whole reason is in --json); a plugin's is its own
            missing = ("is not installed", "could not be imported")
            builtin = info.source == "builtin" and any(m in info.reason for m in missing)
            note = short_note(info.name, info.package) if builtin else info.reason
            extra = extra or (builtin and info.name in BACKENDS_EXTRA)
        table.add_row(
            Text(info.name),
            info.source,
            "yes" if info.available else Text("no", style="red"),
            Text(info.version or "-"),
            warm,
            Text(note),
        )
    console.print(table)
    if extra:
        console.print(
            'The extra [backends] installs them: pip install "formcli[backends]" (from a clone: '
            'pip install ".[backends]").',
            highlight=False,
            markup=False,
        )
