"""``formcli compare``'s own stop handling (``formcli.cli.compare._CompareStop``); the
command's signals end to end are in ``test_interrupt.py``."""

from __future__ import annotations

import signal

import pytest

from formcli.cli.compare import _CompareStop


def test_a_stop_swallowed_where_it_was_raised_is_raised_at_the_next_step():
    """CPython swallows an exception raised in some callbacks (the import machinery's
    ``_get_module_lock``): a SIGINT raised there let ``compare`` run on and exit 0 (a CI
    run of ``test_compare_stopped_by_a_signal_exits_with_its_code``). The next step's
    ``check`` raises it again."""
    with _CompareStop() as stop:
        try:
            stop._handle(signal.SIGINT, None)  # (no log is being written: raised at once)
        except KeyboardInterrupt:
            pass  # swallowed, as a weakref callback would
        with pytest.raises(KeyboardInterrupt):
            stop.check()
        stop._handle(signal.SIGTERM, None)  # a second signal while it stops: ignored
        assert stop.exit_code == 130


def test_no_signal_no_stop():
    with _CompareStop() as stop:
        stop.check()
        assert stop.exit_code == 0
