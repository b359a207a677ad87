"""The notice around numba's compilation: cold or warm cache, and what really happened."""

from __future__ import annotations

import importlib
import io
import sys

import pytest
from rich.console import Console

from formcli.compiled import aot
from formcli.terminal import warmup as kernels

pytest.importorskip("numba")

#: Tests of numba's dispatchers of formcli's own kernels: where the kernels compiled at
#: install are in use there are none, and ``tests/compiled/test_aot.py`` runs this file again with
#: ``FORMCLI_AOT=0``.
jit_kernels = pytest.mark.skipif(
    aot.load() is not None, reason="formcli's kernels are the build's; run by test_aot.py"
)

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


def test_a_compile_before_start_is_reported(probe):
    """Reading a scenario builds a QP (compiling the model's kernel) before ``start``: the
    report counts that compile, from ``__enter__`` on."""
    module = probe()
    console, _ = _console()
    with kernels.KernelWarmup(console) as warmup:
        assert module.plus_one(1) == 2  # compiled between __enter__ and start
        warmup.start()
    assert warmup.compiled is True
    assert warmup.report().startswith("solver kernels compiled in ")


@jit_kernels
def test_the_step_kernels_samples_have_the_types_of_a_closed_loop_step():
    """``KernelWarmup`` compiles them early for their sample types: a closed loop's steps
    (the first one and a later one) call them with no other types."""
    from numba import typeof
    from paths import PAPER

    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import load_scenario

    samples = kernels.step_kernel_samples()
    for kernel, args in samples:
        kernel.compile(tuple(typeof(a) for a in args))
    before = {kernel: set(kernel.signatures) for kernel, _ in samples}
    scenario, _ = load_scenario(PAPER)
    loop = ClosedLoop(scenario)
    loop.step()
    loop.step()
    for kernel, _ in samples:
        assert set(kernel.signatures) == before[kernel], kernel


@jit_kernels
def test_no_background_compile_when_the_sdn_kernel_is_cached(monkeypatch):
    from formcli.solvers.sdn import compile_kernel

    monkeypatch.setenv("FORMCLI_BACKGROUND_COMPILE", "1")  # wanted, whatever the load
    compile_kernel()  # in memory (and so in the cache) in this process
    assert kernels._BackgroundCompile.start() is None


BACKGROUND = """
import io, json
from rich.console import Console
import numba
from formcli import kernels
from formcli.solvers import sdn, sdn_kernel

quiet = Console(file=io.StringIO())
with kernels.KernelWarmup(quiet) as first:  # ended at once: its child is stopped
    child = first._background.process
stopped = child.returncode
index_after_stop = bool(sdn_kernel._implicit_batch._cache._cache_file._load_index())
with kernels.KernelWarmup(quiet) as unused:  # a first step without the SDN
    unused.start()
    unused.finish()
    stopped_at_finish = unused._background.process.poll()
with kernels.KernelWarmup(quiet) as warmup:
    started = warmup._background is not None
    warmup.start()
    sdn.compile_kernel()  # waits for the child, then loads what it compiled
stats = sdn_kernel._implicit_batch.stats
print(json.dumps({
    "stopped": stopped, "index_after_stop": index_after_stop, "started": started,
    "stopped_at_finish": stopped_at_finish,
    "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
    "child": warmup._background.process.returncode, "report": warmup.report(),
}))
"""


def test_the_sdn_kernel_compiles_in_a_child_process_and_the_solve_loads_it(tmp_path):
    """With an empty cache the child compiles the SDN's kernel; this process waits for it
    and loads it from the cache (no compile of its own), and reports a compile. A warmup
    ended before the child is done stops it, and nothing is cached; so does a first step
    that did not solve with the SDN."""
    import json
    import os
    import subprocess

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), FORMCLI_AOT="0")
    env["FORMCLI_BACKGROUND_COMPILE"] = "1"  # whatever the machine's load
    done = subprocess.run(
        [sys.executable, "-c", BACKGROUND], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout.splitlines()[-1])
    assert figures["stopped"] not in (None, 0)  # terminated, not finished
    assert figures["index_after_stop"] is False
    assert figures["stopped_at_finish"] not in (None, 0)  # no SDN solve by the first step
    assert figures["started"] is True and figures["child"] == 0
    assert figures["hits"] == 1 and figures["misses"] == 0
    assert figures["report"].startswith("solver kernels compiled in ")
    assert "not compiled at install: FORMCLI_AOT=0 is set" in figures["report"]


@pytest.mark.parametrize(
    ("setting", "cores", "load", "wanted"),
    [
        ("0", 8, 0.0, False),
        ("1", 1, 9.0, True),
        ("", 2, 0.4, True),
        ("", 2, 1.5, False),  # the other CPU is busy
        ("", 1, 0.0, False),
        ("", 8, 6.5, True),
    ],
)
def test_the_background_compile_runs_when_a_cpu_is_idle_or_when_asked(
    monkeypatch, setting, cores, load, wanted
):
    monkeypatch.setenv("FORMCLI_BACKGROUND_COMPILE", setting)
    monkeypatch.setattr(kernels, "_cores", lambda: cores)
    monkeypatch.setattr(kernels.os, "getloadavg", lambda: (load, load, load))
    assert kernels._background_wanted() is wanted
