"""Tables that fit the terminal: one table when it is wide, several narrower ones when not.

Rich squeezes a table wider than the console by cutting its cells (``[-0.0327, 0…``). Here
the columns are packed, group by group, into as many tables as the width needs; every table
repeats the key column (the robot or the solver), so no value is ever cut.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from rich.console import Console
from rich.measure import Measurement
from rich.table import Table


@dataclass(frozen=True)
class Column:
    """One column: its header, one cell per row, and its justification."""

    header: str
    cells: Sequence[str]
    justify: str = "left"


@dataclass
class Group:
    """Columns kept in one table when they fit together (one concern: torques, errors...)."""

    columns: list[Column] = field(default_factory=list)
    title: str = ""


def fit_tables(
    console: Console, title: str, key: Column, groups: Sequence[Group], width: int | None = None
) -> list[Table]:
    """Tables holding ``key`` and every column of ``groups``, each at most ``width`` wide.

    Groups are packed in order; a group that does not fit beside the previous ones starts a
    new table, and a group wider than the width on its own is split column by column.

    Parameters
    ----------
    console : Console
        The console the tables are measured for.
    title : str
        Title of the first table (followed by its groups' titles when the columns are split);
        the other tables are titled by their groups' titles.
    key : Column
        The column repeated in every table (row names).
    groups : sequence of Group
    width : int, optional
        Characters available; default the console's width.
    """
    width = console.width if width is None else width
    packs: list[list[Group]] = []
    for group in groups:
        if packs and _width(console, key, [*packs[-1], group]) <= width:
            packs[-1].append(group)
            continue
        if _width(console, key, [group]) <= width:
            packs.append([group])
            continue
        for column in group.columns:  # too wide on its own: one column at a time
            part = Group([column], group.title)
            if packs and _width(console, key, [*packs[-1], part]) <= width:
                packs[-1].append(part)
            else:
                packs.append([part])
    tables = []
    for i, pack in enumerate(packs):
        name = "; ".join(dict.fromkeys(g.title for g in pack if g.title))
        if i == 0:
            name = title if len(packs) == 1 or not name else f"{title}: {name}"
        tables.append(_table(name, key, pack))
    return tables


def print_fitted(
    console: Console, title: str, key: Column, groups: Sequence[Group], width: int | None = None
) -> None:
    """Print the tables of :func:`fit_tables`."""
    for table in fit_tables(console, title, key, groups, width):
        console.print(table)


def _table(title: str, key: Column, groups: Sequence[Group]) -> Table:
    table = Table(title=title or None)
    columns = [key, *(c for g in groups for c in g.columns)]
    for column in columns:
        table.add_column(column.header, justify=column.justify, no_wrap=True)
    for row in zip(*(c.cells for c in columns), strict=True):
        table.add_row(*row)
    return table


def _width(console: Console, key: Column, groups: Sequence[Group]) -> int:
    table = _table("", key, groups)
    # measured without the console's limit: Measurement.get clamps to the options' width
    options = console.options.update_width(1_000_000)
    return Measurement.get(console, options, table).maximum


def fixed(value: float, digits: int, sign: bool = False) -> str:
    """``value`` with ``digits`` decimals, never ``-0.0000`` (a value that rounds to zero is
    ``0.0000``, or ``+0.0000`` with ``sign``)."""
    text = f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"
    if float(text) == 0.0:
        text = f"{0.0:+.{digits}f}" if sign else f"{0.0:.{digits}f}"
    return text
