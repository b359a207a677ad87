"""formcli.errors: counts in messages take the singular at 1."""

from __future__ import annotations

from formcli.errors import counted


def test_one_is_singular_and_every_other_count_plural():
    assert counted(1, "step") == "1 step"
    assert [counted(n, "robot") for n in (0, 2, 400)] == ["0 robots", "2 robots", "400 robots"]
    assert counted(1, "entry", "entries") == "1 entry"
    assert counted(3, "entry", "entries") == "3 entries"
    assert counted(12000, "case", grouped=True) == "12,000 cases"
