"""The compiled kernels built ahead of time, at install, into the extension ``formcli._aot``.

``pip install`` compiles the kernels that a run calls from Python (listed in
:data:`KERNELS`) with numba's ahead-of-time compiler for the installing machine's CPU
(``formcli.compiled.build``, run by ``setup.py``). A run then loads them like any extension
module: it imports neither numba nor llvmlite and compiles nothing, so a fresh install's
first run is as quick as the later ones. The modules that hold the kernels (``rollout``,
``formation``, ``solvers.sdn_kernel``) call :func:`load` when they are imported and, when it
returns the module, take its functions instead of numba's just-in-time dispatchers; the
kernels they call internally are then never called from Python, so they stay plain Python.

The build is used only when it is the code of the sources next to it and of this CPU;
otherwise numba compiles the kernels just in time, as without the build, and :func:`status`
says why. Reasons:

- ``FORMCLI_AOT=0`` in the environment, or numba's own ``NUMBA_DISABLE_JIT``,
  ``NUMBA_CPU_NAME`` or ``NUMBA_CPU_FEATURES`` (which ask numba's JIT for a target);
- no build (no C compiler at install, or a source checkout without ``pip install``);
- a kernel source file changed since the build (an editable install being edited: the
  extension holds a digest of its sources, :data:`RECORD`);
- a CPU without every instruction-set feature of the machine that built it (a copied
  environment); the record is read from the extension's file, so none of its code runs
  before this is checked.

The extension's functions check no types. :func:`checked` wraps those called once per control
step so that an argument of another dtype, dimension or memory layout raises ``TypeError``
instead of being read as the declared type; the SDN's kernel, called per QP, is called only
with arrays its caller made (``solvers.sdn``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

#: The kernels the extension holds: name -> (module that defines it, argument types, result
#: type). ``f8``, ``i8`` and ``b1`` are float64, int64 and bool scalars; ``f8[2]`` is a
#: C-contiguous float64 array of 2 dimensions. They are the only types the callers use
#: (``tests/compiled/test_aot.py`` checks numba's compiled signatures against them).
KERNELS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "step_qps": (
        "formcli.model.rollout",
        (
            "f8[2]",
            "f8",
            "f8[2]",
            "f8[2]",
            "f8[2]",
            "f8[3]",
            "f8[1]",
            "f8[2]",
            "b1",
            "b1",
            "i8[1]",
            "b1",
            "f8[1]",
            "f8[1]",
            "f8[1]",
            "f8",
        ),  # fmt: skip
        "(f8[3], f8[2], f8[2], f8[2], f8[2], f8[3], f8[2], f8[3], b1[1])",
    ),
    "plant_steps": ("formcli.model.rollout", ("f8[2]", "f8[2]", "f8[2]", "f8"), "f8[2]"),
    "plan_poses": ("formcli.model.rollout", ("f8[2]", "f8[3]", "f8[2]", "f8[3]"), "none"),
    "shifted_plans": ("formcli.model.rollout", ("f8[3]", "f8[2]", "b1[1]", "f8[3]"), "none"),
    "rates": ("formcli.model.rollout", ("f8",) * 9, "(f8, f8, f8, f8, f8)"),
    "rate_jacobian": ("formcli.model.rollout", ("f8",) * 6, "(f8, f8, f8, f8, f8, f8)"),
    "euler_step": ("formcli.model.rollout", ("f8",) * 12, "(f8, f8, f8, f8, f8)"),
    "step_references": (
        "formcli.model.formation",
        ("f8[2]", "f8[2]", "i8[1]", "f8[1]", "f8[1]", "f8", "b1", "f8", "f8[3]"),
        "none",
    ),
    "step_measures": ("formcli.model.formation", ("f8[2]", "i8[1]", "f8"), "f8[2]"),
    "limit_and_separation_rows": (
        "formcli.model.safety_rows",
        (
            "f8[3]",
            "f8[2]",
            "f8[3]",
            "f8[2]",
            "i8[1]",
            "i8[1]",
            "f8[2]",
            "f8[1]",
            "f8[3]",
            "f8[2]",
            "b1[2]",
            "f8[1]",
            "f8",
            "f8",
            "i8[1]",
            "i8",
        ),  # fmt: skip
        "(f8[3], f8[3], f8[2], f8[2], b1[2], b1[1])",
    ),
    "neighbour_inputs": (
        "formcli.model.safety_rows",
        ("i8[2]", "i8[1]", "i8", "i8", "f8[3]", "i8[1]", "f8[1]", "f8", "b1[1]"),
        "(f8[3], f8[2], b1[2])",
    ),
    "nearest_robots": ("formcli.model.proximity", ("f8[2]", "i8[1]", "i8", "f8"), "i8[2]"),
    "closest_pairs": (
        "formcli.model.proximity",
        ("f8[2]", "f8[1]", "f8"),
        "(f8[1], i8[1], i8[1], i8[1], f8[1])",
    ),
    "_implicit_batch": (
        "formcli.solvers.sdn_kernel",
        ("f8[1]", "i8", "i8", "f8[1]", "f8", "f8", "i8", "f8", "f8[1]"),
        "none",
    ),
}

#: The files whose code the extension holds, relative to the installed package ``formcli``
#: (``solvers/`` is ``formcli.solvers``): the build records their digest.
SOURCES = (
    "model/rollout.py",
    "model/formation.py",
    "model/safety_rows.py",
    "model/proximity.py",
    "solvers/sdn_kernel.py",
    "compiled/aot.py",
    "compiled/build.py",
)

#: The extension's function that returns the build's record, a JSON object: ``sources``
#: (:func:`source_digest` at the build) and ``cpu`` (the building machine's
#: :func:`cpu_features`). Exporting it keeps the record's text in the file, where
#: :func:`load` reads it (:func:`_read_record`) without calling the extension.
RECORD = "_build_record"

_PACKAGE = Path(__file__).resolve().parents[1]  # formcli/, this module's folder's parent
#: numba's settings that ask its JIT for a target, and their values that do not
_JIT_SETTINGS = {
    "NUMBA_DISABLE_JIT": ("", "0"),
    "NUMBA_CPU_NAME": ("", "host"),
    "NUMBA_CPU_FEATURES": ("",),
}
#: How the record's text begins in the extension's file (``formcli.compiled.build``)
_RECORD_START = b'{"formcli_aot_record": 1, '

_state: dict[str, Any] = {}


def source_paths() -> list[Path]:
    """The files of :data:`SOURCES` as this installation holds them."""
    solvers = _PACKAGE / "solvers"
    if not solvers.is_dir():  # a source checkout or an editable install: the top-level folder
        solvers = _PACKAGE.parent / "solvers"
    return [
        solvers / name.removeprefix("solvers/") if name.startswith("solvers/") else _PACKAGE / name
        for name in SOURCES
    ]


def source_digest(paths: list[Path] | None = None) -> str:
    """SHA-256 (hex) of the files of :data:`SOURCES`, in that order."""
    digest = hashlib.sha256()
    for path in paths if paths is not None else source_paths():
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


#: /proc/cpuinfo flags of instruction-set extensions (x86): what LLVM may use for a CPU model
#: and its features. Other flags (``hypervisor``, ``pti``, ...) change with the kernel or the
#: virtual machine's host, not with what the code can run.
_ISA_FLAGS = re.compile(
    r"^(sse|ssse3|avx|fma|f16c|bmi|adx|abm|lzcnt|movbe|popcnt|aes|pclmul|sha|vaes|vpclmul"
    r"|gfni|amx|rdrand|rdseed|xsave|cx16|fsgsbase|3dnowprefetch|clflushopt|clwb|movdir"
    r"|serialize|cldemote|waitpkg|asimd|sve|fp|neon)"
)


def cpu_features() -> list[str]:
    """This CPU's instruction-set features (sorted): the single features numpy detects
    (``numpy:AVX2``, on every system) and, on Linux, the instruction-set flags of
    ``/proc/cpuinfo``."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__
    # (its groups, ``X86_V4``, ``AVX512_SKX``, ..., read False when NPY_DISABLE_CPU_FEATURES
    # turns numpy's own kernels for them off; the single features are the CPU's)
    features = {f"numpy:{name}" for name, on in __cpu_features__.items() if on and "_" not in name}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            for line in cpuinfo:
                key, _, value = line.partition(":")
                if key.strip() in ("flags", "Features"):  # x86, arm
                    features.update(f for f in value.split() if _ISA_FLAGS.match(f))
                    break
    except OSError:
        pass
    return sorted(features)


def load() -> ModuleType | None:
    """The extension ``formcli._aot`` when it may be used here (see the module's docstring),
    else None; decided once per process."""
    if "module" not in _state:
        _state["module"], _state["status"] = _decide()
    return _state["module"]


def status() -> str:
    """``"ahead-of-time"`` when :func:`load` returns the extension, else why numba compiles
    the kernels just in time (one sentence)."""
    load()
    return _state["status"]


def _decide() -> tuple[ModuleType | None, str]:
    if os.environ.get("FORMCLI_AOT", "") == "0":
        return None, "just in time: FORMCLI_AOT=0 is set"
    for name, harmless in _JIT_SETTINGS.items():
        if os.environ.get(name, "") not in harmless:
            return None, f"just in time: {name} is set"
    try:
        record = _read_record()
        sources, cpu = record["sources"], record["cpu"]
    except FileNotFoundError:
        return None, "just in time: no ahead-of-time build is installed"
    except (OSError, ValueError, KeyError, TypeError):
        return None, "just in time: the ahead-of-time build has no record of its sources"
    try:
        digest = source_digest()
    except OSError:
        return None, "just in time: a kernel source file cannot be read"
    if digest != sources:
        return None, "just in time: the kernel sources changed since the ahead-of-time build"
    if not set(cpu) <= set(cpu_features()):
        return None, "just in time: this CPU lacks features of the one the build was made for"
    try:
        extension = _import_extension()
    except ImportError:
        return None, "just in time: the ahead-of-time build cannot be loaded"
    return extension, "ahead-of-time"


def _read_record() -> dict[str, Any]:
    """The build's record (:data:`RECORD`), read from the extension's file, not called: the
    extension's code is for the building CPU, and may not run on this one before it is
    checked. FileNotFoundError when there is no extension."""
    import importlib.util

    spec = importlib.util.find_spec("formcli._aot")  # (found, not imported)
    if spec is None or not spec.origin:
        raise FileNotFoundError("formcli._aot")
    data = Path(spec.origin).read_bytes()
    at = data.index(_RECORD_START)  # ValueError without one
    record, _ = json.JSONDecoder().raw_decode(data[at : at + (1 << 16)].decode("latin-1"))
    return record


def _import_extension() -> ModuleType:
    """``formcli._aot``, imported once the record allows it."""
    from formcli import _aot

    return _aot


def checked(name: str, kernel: Callable[..., Any]) -> Callable[..., Any]:
    """``kernel`` (the extension's function ``name``), raising ``TypeError`` for an array
    argument that is not a C-contiguous array of the dtype and dimension of :data:`KERNELS`
    (the extension would read its memory as one)."""
    import numpy as np

    dtypes = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "b1": np.dtype(np.bool_)}
    arrays = [
        (i, dtypes[spec[:2]], int(spec[3]))
        for i, spec in enumerate(KERNELS[name][1])
        if spec.endswith("]")
    ]
    ndarray = np.ndarray

    def call(*args: Any) -> Any:
        for i, dtype, ndim in arrays:
            a = args[i]
            if not (
                type(a) is ndarray and a.dtype == dtype and a.ndim == ndim and a.flags.c_contiguous
            ):
                raise TypeError(
                    f"{name}: argument {i} must be a C-contiguous {dtype} array of {ndim} "
                    f"dimensions, not {type(a).__name__} {getattr(a, 'dtype', '')} "
                    f"{getattr(a, 'shape', '')}"
                )
        return kernel(*args)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = kernel.__doc__
    call.__wrapped__ = kernel  # type: ignore[attr-defined]
    return call


def plain(*args: Any, **options: Any) -> Any:
    """A stand-in for ``numba.njit`` (with or without options) that leaves the function
    plain Python: the kernels' modules decorate with it when :func:`load` returns the
    extension, whose functions :func:`bind` then puts in place."""
    if args and callable(args[0]):
        return args[0]
    return lambda fn: fn


_uncached_said = False  # the one line of `without_unwritable_cache` was printed


def without_unwritable_cache(njit: Any) -> Any:
    """``njit`` (numba's) that compiles a kernel without its disk cache when numba finds no
    cache directory it can write (a read-only install, an unwritable ``NUMBA_CACHE_DIR``):
    numba raises ``RuntimeError: cannot cache function`` when the kernel is decorated, and a
    cache that cannot be written should cost the compile's time at every run, not the run.
    Says so once per process, in one line on stderr."""

    def decorator(*args: Any, **options: Any) -> Any:
        if args and callable(args[0]):
            return decorator(**options)(args[0])

        def decorate(fn: Any) -> Any:
            global _uncached_said
            try:
                return njit(**options)(fn)
            except RuntimeError as exc:
                if not options.get("cache") or "cannot cache" not in str(exc):
                    raise
            if not _uncached_said:
                _uncached_said = True
                sys.stderr.write(
                    "formcli: numba cannot write its cache of the kernels (a read-only "
                    "install, or NUMBA_CACHE_DIR not writable); compiling them without a "
                    "cache, again at every run: set NUMBA_CACHE_DIR to a writable folder\n"
                )
            return njit(**{**options, "cache": False})(fn)

        return decorate

    return decorator


def bind(namespace: dict[str, Any], module: str, unchecked: frozenset[str] = frozenset()) -> None:
    """Replace the kernels of ``module`` (its ``globals()``, ``namespace``) by the extension's
    functions: :func:`checked` ones, but for the names in ``unchecked``, whose callers pass
    only arrays they made."""
    extension = load()
    assert extension is not None
    for name, (owner, args, _) in KERNELS.items():
        if owner != module:
            continue
        kernel = getattr(extension, name)
        if name not in unchecked and any(a.endswith("]") for a in args):
            kernel = checked(name, kernel)
        namespace[name] = kernel
