"""The epoch of a run's log: when its scenario time 0 is on the wall clock.

Foxglove shows log times as dates, so a log whose times start at 0 reads "1970-01-01". A log
written by ``formcli run`` or ``formcli compare`` therefore has the run's wall-clock start
(whole seconds, UTC) as its epoch: log time = epoch + scenario time. ``FORMCLI_EPOCH``
chooses another one: whole seconds since 1970-01-01 UTC (``0`` gives log times equal to the
scenario time, as before) or an ISO 8601 date (``2026-01-01T00:00:00Z``; UTC when it has no
zone). The golden logs use :data:`formcli.golden.GOLDEN_EPOCH`, so they stay deterministic.
"""

from __future__ import annotations

import calendar
import os
import time
from collections.abc import Mapping
from datetime import datetime

from formcli.errors import UserError

EPOCH_ENV = "FORMCLI_EPOCH"
"""Environment variable that sets the log's epoch."""

_MAX_SECONDS = 2**63 // 10**9 // 2  # half the range of MCAP's u64 nanoseconds: room for a run


class EpochError(UserError):
    """``FORMCLI_EPOCH`` is not a time."""


def parse_epoch(text: str) -> int:
    """``FORMCLI_EPOCH``'s value as ns since 1970-01-01 UTC.

    Raises
    ------
    EpochError
        Not whole seconds nor an ISO 8601 date, or before 1970 or too far ahead.
    """
    text = text.strip()
    try:
        seconds, nanos = int(text), 0
    except ValueError:
        try:
            when = datetime.fromisoformat(text.replace("Z", "+00:00").replace("z", "+00:00"))
        except ValueError:
            raise EpochError(
                f"{EPOCH_ENV}={text!r} is not a time; give whole seconds since 1970-01-01 UTC "
                "(0 makes log times the scenario time) or an ISO 8601 date such as "
                "2026-01-01T00:00:00Z"
            ) from None
        seconds = (
            calendar.timegm(when.utctimetuple())
            if when.tzinfo
            else calendar.timegm(when.timetuple())
        )
        nanos = when.microsecond * 1000
    if not 0 <= seconds <= _MAX_SECONDS:
        raise EpochError(
            f"{EPOCH_ENV}={text!r} is out of range; give a time from 1970-01-01 UTC on "
            f"(at most {_MAX_SECONDS} s)"
        )
    return seconds * 10**9 + nanos


def run_epoch_ns(environ: Mapping[str, str] | None = None) -> int:
    """The epoch (ns) of a log started now: ``FORMCLI_EPOCH`` when set, else the wall clock
    in whole seconds.

    Raises
    ------
    EpochError
        ``FORMCLI_EPOCH`` is set but not a time.
    """
    value = (os.environ if environ is None else environ).get(EPOCH_ENV, "")
    if value.strip():
        return parse_epoch(value)
    return time.time_ns() // 10**9 * 10**9
