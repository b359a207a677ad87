"""Tests of formcli.signals: one handler for SIGINT and SIGTERM, the previous ones restored."""

from __future__ import annotations

import os
import signal

import pytest

from formcli.signals import StopSignals


def test_first_signal_asks_to_stop_second_stops_at_once_and_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM)
    with StopSignals() as stop:
        assert stop.signum is None and stop.exit_code == 0 and stop.name == ""
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signum == signal.SIGTERM
        assert (stop.name, stop.exit_code) == ("SIGTERM", 143)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_restore_can_ignore_the_signals_while_the_process_exits():
    before = signal.getsignal(signal.SIGINT)
    stop = StopSignals().__enter__()
    stop._restore(ignore=True)
    try:
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
