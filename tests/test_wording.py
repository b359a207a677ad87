"""formcli.wording: counts in messages take the singular at 1."""

from __future__ import annotations

from formcli.wording import counted


def test_one_is_singular_and_every_other_count_plural():
    assert counted(1, "step") == "1 step"
    assert [counted(n, "robot") for n in (0, 2, 400)] == ["0 robots", "2 robots", "400 robots"]
    assert counted(1, "entry", "entries") == "1 entry"
    assert counted(3, "entry", "entries") == "3 entries"
    assert counted(12000, "case", grouped=True) == "12,000 cases"


def test_a_value_that_rounds_to_zero_prints_without_a_minus_sign():
    from formcli.wording import fixed

    assert fixed(-1e-9, 4) == "0.0000"  # not -0.0000 (issue 23: tables printed [-0.0000, ...])
    assert fixed(-0.0, 4) == "0.0000"
    assert fixed(-1e-9, 4, sign=True) == "+0.0000"
    assert fixed(-0.00005, 4) == "-0.0001" and fixed(0.25, 2, sign=True) == "+0.25"
