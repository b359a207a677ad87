"""Counts in messages: ``1 step``, ``2 steps`` (one place for the singular and the plural)."""

from __future__ import annotations


def counted(count: int, noun: str, plural: str | None = None, grouped: bool = False) -> str:
    """``count`` followed by ``noun``, in the plural unless ``count`` is 1.

    Parameters
    ----------
    count : int
    noun : str
        The singular (``"step"``, ``"QP"``).
    plural : str, optional
        The plural when it is not ``noun + "s"`` (``"entries"``).
    grouped : bool
        Write the count with thousands separators (``12,000``).

    Examples
    --------
    >>> counted(1, "step"), counted(0, "robot"), counted(12000, "case", grouped=True)
    ('1 step', '0 robots', '12,000 cases')
    """
    word = noun if count == 1 else (plural or f"{noun}s")
    return f"{count:,} {word}" if grouped else f"{count} {word}"


def fixed(value: float, digits: int, sign: bool = False) -> str:
    """``value`` with ``digits`` decimals, never ``-0.0000`` (a value that rounds to zero is
    ``0.0000``, or ``+0.0000`` with ``sign``)."""
    text = f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"
    if float(text) == 0.0:
        text = f"{0.0:+.{digits}f}" if sign else f"{0.0:.{digits}f}"
    return text
