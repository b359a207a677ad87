"""The notice around numba's compilation: cold or warm cache, and what really happened."""

from __future__ import annotations

import importlib
import io
import sys

import pytest
from rich.console import Console

from formcli import kernels

pytest.importorskip("numba")

SOURCE = """
from numba import njit


@njit(cache=True)
def plus_one(x):
    return x + 1
"""


@pytest.fixture
def probe(tmp_path, monkeypatch):
    """A module of one cached kernel, in a directory of its own (numba caches beside it)."""
    (tmp_path / "kernel_probe.py").write_text(SOURCE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(kernels, "_PACKAGES", ("kernel_probe",))

    def load():
        sys.modules.pop("kernel_probe", None)
        return importlib.import_module("kernel_probe")

    yield load
    sys.modules.pop("kernel_probe", None)


def _console() -> tuple[Console, io.StringIO]:
    out = io.StringIO()
    return Console(file=out, width=200, color_system=None), out


def test_cold_cache_says_it_compiles_and_reports_the_compilation(probe):
    module = probe()
    assert kernels.cache_state() == "cold"
    console, out = _console()
    with kernels.KernelWarmup(console) as warmup:
        warmup.start()
        assert module.plus_one(1) == 2
    assert "compiling solver kernels (first run only)" in out.getvalue()
    assert warmup.compiled is True
    assert warmup.report().startswith("solver kernels compiled in ")


def test_warm_cache_loads_quietly_and_says_so(probe):
    probe().plus_one(1)  # fills the cache
    module = probe()  # a new process would see this: the same file, a fresh dispatcher
    assert kernels.cache_state() == "warm"
    console, out = _console()
    with kernels.KernelWarmup(console) as warmup:
        warmup.start()
        assert module.plus_one(2) == 3
    assert out.getvalue() == ""  # nothing to wait for: no notice in a log
    assert warmup.compiled is False
    assert warmup.report().startswith("solver kernels loaded from numba's cache in ")


def test_nothing_to_say_without_kernels(monkeypatch):
    monkeypatch.setattr(kernels, "_PACKAGES", ("no_such_package",))
    console, out = _console()
    with kernels.KernelWarmup(console) as warmup:
        warmup.start()
    assert warmup.report() is None and out.getvalue() == ""


def test_kernels_already_in_memory_are_not_reported(probe):
    module = probe()
    module.plus_one(1)
    console, out = _console()
    with kernels.KernelWarmup(console) as warmup:
        warmup.start()
        module.plus_one(3)
    assert warmup.compiled is False and warmup.loaded is False
    assert warmup.report() is None


def test_a_helper_called_only_from_another_kernel_does_not_make_the_cache_cold(
    tmp_path, monkeypatch
):
    (tmp_path / "kernel_pair.py").write_text(
        SOURCE
        + """

@njit(cache=True)
def plus_two(x):
    return plus_one(plus_one(x))
"""
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(kernels, "_PACKAGES", ("kernel_pair",))
    try:
        assert importlib.import_module("kernel_pair").plus_two(1) == 3
        sys.modules.pop("kernel_pair")
        importlib.import_module("kernel_pair")
        assert kernels.cache_state() == "warm"
    finally:
        sys.modules.pop("kernel_pair", None)
