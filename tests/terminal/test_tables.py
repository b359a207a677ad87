"""Tables fitted to the terminal: split by concern when narrow, never a value cut."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from formcli.terminal.tables import Column, Group, fit_tables, print_fitted

KEY = Column("robot", ["leader", "follower1", "follower2"])
GROUPS = [
    Group([Column(f"signal {i} (N·m)", [f"[-0.{i}327, 0.{i}610]"] * 3) for i in range(2)], "a"),
    Group([Column(f"speed {i} (m/s)", [f"[0.8{i}00, 1.0{i}08]"] * 3) for i in range(2)], "b"),
    Group([Column("error (m)", ["-", "+0.0001", "-0.0002"], "right")], "c"),
]


def _printed(width: int) -> str:
    out = io.StringIO()
    console = Console(file=out, width=width, color_system=None)
    print_fitted(console, "title", KEY, GROUPS)
    return out.getvalue()


@pytest.mark.parametrize("width", [50, 80, 200])
def test_no_line_is_wider_than_the_console_and_nothing_is_cut(width):
    text = _printed(width)
    assert "…" not in text
    assert max(len(line) for line in text.splitlines()) <= width
    for column in [KEY, *(c for g in GROUPS for c in g.columns)]:
        assert column.header in text
        for cell in column.cells:
            assert cell in text


def test_one_table_when_wide_split_by_group_when_narrow():
    wide = Console(file=io.StringIO(), width=200)
    assert len(fit_tables(wide, "title", KEY, GROUPS)) == 1
    narrow = Console(file=io.StringIO(), width=80)
    tables = fit_tables(narrow, "title", KEY, GROUPS)
    assert len(tables) > 1
    # every table repeats the key column; each group stays whole at this width
    headers = [[c.header for c in t.columns] for t in tables]
    assert all(h[0] == "robot" for h in headers)
    for group in GROUPS:
        names = [c.header for c in group.columns]
        assert any(all(n in h for n in names) for h in headers)
    assert str(tables[1].title) in {"a", "b", "c", "b; c"}


def test_a_group_too_wide_on_its_own_is_split_by_column():
    narrow = Console(file=io.StringIO(), width=45)
    tables = fit_tables(narrow, "title", KEY, GROUPS[:1])
    assert len(tables) == 2


def test_a_value_that_rounds_to_zero_prints_without_a_minus_sign():
    from formcli.terminal.tables import fixed

    assert fixed(-1e-9, 4) == "0.0000"  # not -0.0000 (issue 23: tables printed [-0.0000, ...])
    assert fixed(-0.0, 4) == "0.0000"
    assert fixed(-1e-9, 4, sign=True) == "+0.0000"
    assert fixed(-0.00005, 4) == "-0.0001" and fixed(0.25, 2, sign=True) == "+0.25"
