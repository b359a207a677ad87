"""The kernels compiled at install (``formcli.compiled.aot``): when they are used, their type
checks, the just-in-time fallback, and that a run with them imports no numba."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import types

import numpy as np
import pytest
from paths import PAPER, ROOT

from formcli.compiled import aot

BUILT = aot.load() is not None


def _fresh_decision(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(aot, "_state", {})


def test_the_build_is_used_wherever_it_could_be_made():
    """An install on a machine with a C compiler has the build, and uses it; an editable
    install whose kernel sources were edited since falls back (and says so)."""
    reason = aot.status()
    if "changed since" in reason:
        pytest.skip(f"{reason}: `pip install -e .` rebuilds it")
    if os.environ.get("FORMCLI_AOT") == "0" or any(
        os.environ.get(name) for name in ("NUMBA_DISABLE_JIT", "NUMBA_CPU_NAME")
    ):
        pytest.skip(reason)
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: the install could not build the kernels")
    assert reason == "ahead-of-time"
    assert BUILT


@pytest.mark.parametrize(
    ("name", "value", "says"),
    [
        ("FORMCLI_AOT", "0", "FORMCLI_AOT=0 is set"),
        ("NUMBA_CPU_NAME", "generic", "NUMBA_CPU_NAME is set"),
        ("NUMBA_DISABLE_JIT", "1", "NUMBA_DISABLE_JIT is set"),
    ],
)
def test_settings_that_ask_for_numbas_jit_are_obeyed(monkeypatch, name, value, says):
    _fresh_decision(monkeypatch)
    for other in ("FORMCLI_AOT", "NUMBA_DISABLE_JIT", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES"):
        monkeypatch.delenv(other, raising=False)
    monkeypatch.setenv(name, value)
    assert aot.load() is None
    assert aot.status() == f"just in time: {says}"


def _record(monkeypatch, sources: str, cpu: list[str]) -> types.ModuleType:
    """A stand-in for the extension, of this record."""
    extension = types.ModuleType("formcli._aot")
    monkeypatch.setattr(aot, "_read_record", lambda: {"sources": sources, "cpu": cpu})
    monkeypatch.setattr(aot, "_import_extension", lambda: extension)
    _fresh_decision(monkeypatch)
    for name in ("FORMCLI_AOT", "NUMBA_DISABLE_JIT", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES"):
        monkeypatch.delenv(name, raising=False)
    return extension


def test_the_build_of_these_sources_for_this_cpu_is_used(monkeypatch):
    extension = _record(monkeypatch, aot.source_digest(), aot.cpu_features())
    assert aot.load() is extension
    assert aot.status() == "ahead-of-time"


def test_a_build_of_other_sources_is_not_used(tmp_path, monkeypatch):
    """An edited kernel (an editable install) no longer matches the build's digest."""
    paths = aot.source_paths()
    copies = []
    for path in paths:
        copy = tmp_path / path.name
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    digest = aot.source_digest(copies)
    _record(monkeypatch, digest, aot.cpu_features())
    monkeypatch.setattr(aot, "source_paths", lambda: copies)
    assert aot.source_digest() == digest
    copies[0].write_text(copies[0].read_text() + "\n# edited\n")
    assert aot.load() is None
    assert aot.status() == (
        "just in time: the kernel sources changed since the ahead-of-time build"
    )


def test_a_build_for_a_cpu_with_more_features_is_not_used(monkeypatch):
    _record(monkeypatch, aot.source_digest(), [*aot.cpu_features(), "numpy:WARP9"])
    assert aot.load() is None
    assert "lacks features" in aot.status()


def test_without_the_extension_or_its_record_nothing_is_loaded(monkeypatch):
    _record(monkeypatch, aot.source_digest(), aot.cpu_features())

    def without(error: Exception):
        def read() -> dict:
            raise error

        monkeypatch.setattr(aot, "_read_record", read)
        _fresh_decision(monkeypatch)
        assert aot.load() is None
        return aot.status()

    assert without(FileNotFoundError("formcli._aot")) == (
        "just in time: no ahead-of-time build is installed"
    )
    assert without(ValueError("no record")) == (
        "just in time: the ahead-of-time build has no record of its sources"
    )


def test_the_record_is_read_from_the_file_without_running_the_extension(tmp_path, monkeypatch):
    """The extension's code is the building CPU's: its record is found in the file's bytes
    (where the build's string constant is), before anything of it runs."""
    import importlib.machinery

    fake = tmp_path / "_aot.so"
    fake.write_bytes(b"\x7fELF junk " + aot._RECORD_START + b'"sources": "abc", "cpu": []} tail')
    spec = importlib.machinery.ModuleSpec("formcli._aot", None, origin=str(fake))
    monkeypatch.setattr("importlib.util.find_spec", lambda name: spec)
    assert aot._read_record() == {"formcli_aot_record": 1, "sources": "abc", "cpu": []}
    if BUILT:  # and the real one's record is this machine's, of these sources
        monkeypatch.undo()
        record = aot._read_record()
        assert record["sources"] == aot.source_digest()
        assert set(record["cpu"]) <= set(aot.cpu_features())


def test_harmless_numba_settings_keep_the_build(monkeypatch):
    _record(monkeypatch, aot.source_digest(), aot.cpu_features())
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "0")
    monkeypatch.setenv("NUMBA_CPU_NAME", "host")
    assert aot.status() == "ahead-of-time"


def test_cpu_features_are_instruction_sets_only():
    features = aot.cpu_features()
    assert any(f.startswith("numpy:") for f in features)
    assert not {"hypervisor", "pti", "tsc_known_freq", "arch_capabilities"} & set(features)
    # numpy's dispatch groups read False when NPY_DISABLE_CPU_FEATURES turns them off
    assert not any(f.startswith("numpy:") and "_" in f[6:] for f in features)


def test_numpys_disabled_kernels_do_not_change_the_cpus_features():
    """``NPY_DISABLE_CPU_FEATURES`` (tests/test_cpu_features.py) turns numpy's own AVX-512
    kernels off, not the CPU's: the build stays usable under it."""
    code = "import json; from formcli import aot; print(json.dumps(aot.cpu_features()))"
    seen = []
    for disabled in ("", "X86_V4 AVX512_ICL AVX512_SPR"):
        env = dict(os.environ, NPY_DISABLE_CPU_FEATURES=disabled)
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        seen.append(json.loads(done.stdout.splitlines()[-1]))
    assert seen[0] == seen[1]


def test_checked_refuses_what_the_extension_would_misread():
    seen = []
    kernel = aot.checked("step_measures", lambda *args: seen.append(args) or "ok")
    states, leaders = np.zeros((3, 5)), np.array([-1, 0, 1], dtype=np.int64)
    assert kernel(states, leaders, 0.0) == "ok"
    for bad in (
        (states.astype(np.float32), leaders),  # another dtype
        (states[:, :3], leaders),  # not C-contiguous
        (states[0], leaders),  # another dimension
        (states, leaders.astype(np.int32)),
        (states.tolist(), leaders),  # not an array
    ):
        with pytest.raises(TypeError, match="step_measures: argument"):
            kernel(*bad, 0.0)
    assert len(seen) == 1


def _kernel_modules() -> dict:
    """The modules that hold the kernels of :data:`aot.KERNELS`, by the names it gives them
    (``formcli.solvers`` is the top-level ``solvers`` in a source checkout)."""
    import importlib

    from formcli.solvers import sdn_kernel

    names = {module for module, _, _ in aot.KERNELS.values()}
    return {
        name: sdn_kernel if name == "formcli.solvers.sdn_kernel" else importlib.import_module(name)
        for name in names
    }


def test_the_table_matches_the_kernels_signatures():
    """With the build, each kernel is the extension's; without it, numba's, and it takes as
    many arguments as :data:`aot.KERNELS` declares."""
    import inspect

    modules = _kernel_modules()
    for name, (module, args, _) in aot.KERNELS.items():
        kernel = getattr(modules[module], name)
        if BUILT:  # the extension's function, checked when it takes arrays (but the SDN's)
            assert getattr(kernel, "__wrapped__", kernel) is getattr(aot.load(), name)
            takes_arrays = any(a.endswith("]") for a in args)
            assert hasattr(kernel, "__wrapped__") is (takes_arrays and name != "_implicit_batch")
        else:  # numba's dispatcher of the source (test_the_kernel_tests_pass_with_numbas_jit)
            assert len(inspect.signature(kernel.py_func).parameters) == len(args), name


@pytest.mark.skipif(BUILT, reason="the JIT's dispatchers: run by the test below")
def test_the_callers_use_only_the_tables_types():
    """Under the JIT, every signature numba compiled for a kernel, after a closed loop with
    a follower and every Python caller of the model, is the one :data:`aot.KERNELS` gives it
    (the build has only that one)."""
    from paths import SCENARIOS

    from formcli.compiled import build as aot_build
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.model import formation, robot
    from formcli.safety import Body, SafetyTracker
    from formcli.scenario import load_scenario

    scenario, _ = load_scenario(SCENARIOS / "offslot.yaml")
    list(ClosedLoop(scenario).run(3))
    SafetyTracker([Body("a", 0.1), Body("b", 0.1)]).add_step(0.0, np.eye(2, 5))
    params = robot.RobotParams()
    robot.step(params, np.zeros(5), np.zeros(2), 0.05)
    robot.step_jacobians(params, np.zeros(5), 0.05)
    robot.derivative(params, np.zeros(5), np.zeros(2))
    params.input_matrix()
    formation.measure(np.zeros(3), np.ones(3), "lateral")
    known = aot_build._types()
    modules = _kernel_modules()
    for name, (module, args, _) in aot.KERNELS.items():
        compiled = getattr(modules[module], name).signatures
        assert compiled, name
        assert set(compiled) == {tuple(known[a] for a in args)}, (name, compiled)


RUN = """
import json, sys, tempfile, os
import formcli
from formcli import aot
run = formcli.run(sys.argv[1], log=os.path.join(tempfile.mkdtemp(), "run.mcap"))
print(json.dumps({"status": aot.status(), "numba": "numba" in sys.modules,
                  "llvmlite": "llvmlite" in sys.modules, "completed": run.completed}))
"""


@pytest.mark.skipif(not BUILT, reason=aot.status())
def test_a_run_with_the_build_imports_no_numba():
    done = subprocess.run(
        [sys.executable, "-c", RUN, str(PAPER)],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    seen = json.loads(done.stdout.splitlines()[-1])
    assert seen == {"status": "ahead-of-time", "numba": False, "llvmlite": False, "completed": True}


@pytest.mark.skipif(not BUILT, reason="without the build these tests already ran with the JIT")
def test_the_kernel_tests_pass_with_numbas_jit():
    """``tests/terminal/test_warmup.py`` (numba's dispatchers, cache and background compile), the
    robot model's and the SDN's tests and this file's, again with the kernels compiled just
    in time (``tests/test_cpu_features.py`` runs the loop's and the golden logs' tests under
    the JIT for a generic CPU). This run compiles for that generic CPU too: numba's cache is
    keyed on the CPU, so the kernels are compiled once (30-50 s) for both runs, not twice."""
    command = [
        sys.executable,
        "-m",
        "pytest",
        "-q",
        "-x",
        "-p",
        "no:cacheprovider",
        "tests/terminal/test_warmup.py",
        "tests/model/test_robot.py",
        "tests/model/test_proximity.py",
        "tests/solvers/test_sdn.py",
        "tests/compiled/test_aot.py",
        # (it sets FORMCLI_AOT=0 itself: it has already run with the JIT)
        "--deselect=tests/terminal/test_warmup.py::"
        "test_the_sdn_kernel_compiles_in_a_child_process_and_the_solve_loads_it",
    ]
    run = subprocess.run(
        command,
        cwd=ROOT,
        env=_generic_jit(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, (
        f"FORMCLI_AOT=0 NUMBA_CPU_NAME=generic {' '.join(command)}:\n{run.stdout[-4000:]}"
    )


def _generic_jit() -> dict[str, str]:
    """The environment of a run with the JIT for a generic x86-64 (as test_cpu_features')."""
    env = dict(os.environ, FORMCLI_AOT="0", NUMBA_CPU_NAME="generic")
    env.pop("NUMBA_CPU_FEATURES", None)
    return env


# ---------------------------------------------------- a cache that cannot be written (issue 24)

_NO_CACHE_DIR = """
import numba.core.caching as caching

# As on a read-only install with an unwritable NUMBA_CACHE_DIR: numba's one locator left
# fails (NUMBA_CACHE_DIR lies below a regular file), so it finds no cache directory.
caching.CacheImpl._locator_classes = [caching.UserProvidedCacheLocator]
from formcli.model import rollout, formation  # noqa: E402,F401
from formcli.solvers import sdn_kernel  # noqa: E402,F401

print(rollout.rates(2.0, 0.05, 0.05, 1.0, 0.0, 1.0, 0.0, 0.1, 0.1))
"""


def test_an_unwritable_jit_cache_compiles_without_it_and_says_so_once(tmp_path):
    import subprocess
    import sys

    blocker = tmp_path / "file"
    blocker.write_text("")
    env = dict(os.environ, FORMCLI_AOT="0", NUMBA_CACHE_DIR=str(blocker / "cache"))
    result = subprocess.run(
        [sys.executable, "-c", _NO_CACHE_DIR], capture_output=True, text=True, env=env, timeout=300
    )
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and "cannot cache function" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines == [
        "formcli: numba cannot write its cache of the kernels (a read-only install, or "
        "NUMBA_CACHE_DIR not writable); compiling them without a cache, again at every run: "
        "set NUMBA_CACHE_DIR to a writable folder"
    ]
    assert result.stdout.strip().startswith("(")  # the kernel ran, compiled without a cache
