"""Build-time only: compile :data:`formcli.compiled.aot.KERNELS` into the extension
``formcli._aot``.

``setup.py`` calls :func:`build` while ``pip install`` builds the package; it needs numba
and a C compiler (numba's ahead-of-time compiler, ``numba.pycc``, links the module with the
C toolchain that builds Python extensions). Run by hand from a checkout::

    python -m formcli.compiled.build formcli    # writes formcli/_aot*.so

Each kernel is exported through a one-line wrapper that calls numba's dispatcher, so that it
is compiled with its own options (the SDN's ``fastmath`` flags), for this machine's CPU
model and features exactly as numba's just-in-time compiler targets it: both compile the same
code the same way, and the extension is used only on a CPU with every feature of this one
(:mod:`formcli.compiled.aot`).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

from formcli.compiled import aot


def _types() -> dict[str, Any]:
    from numba import types

    scalars = {"f8": types.float64, "i8": types.int64, "b1": types.boolean}
    arrays = {
        f"{code}[{ndim}]": types.Array(scalar, ndim, "C")
        for code, scalar in scalars.items()
        for ndim in (1, 2, 3)
    }
    return {**scalars, **arrays, "none": types.none, "str": types.unicode_type}


def _result_type(spec: str, known: dict[str, Any]) -> Any:
    from numba import types

    if spec.startswith("("):
        return types.Tuple([known[part.strip()] for part in spec[1:-1].split(",")])
    return known[spec]


def _kernel_modules(sources: list[Path]) -> dict[str, ModuleType]:
    """The kernels' modules, imported for numba's JIT (never from an older build).

    They are imported by the names :data:`formcli.compiled.aot.KERNELS` gives them: this
    folder sits below the model and the solvers whose kernels it compiles, and knows them by
    the table alone (docs/ARCHITECTURE.md, "Layers").
    """
    os.environ["FORMCLI_AOT"] = "0"
    modules: dict[str, ModuleType] = {}
    for name in dict.fromkeys(module for module, _, _ in aot.KERNELS.values()):
        if name.startswith("formcli.solvers."):
            module = sys.modules.get(name)
            if module is None:  # a source checkout: solvers/ is not installed as formcli.solvers
                file = name.removeprefix("formcli.").replace(".", "/") + ".py"
                source = sources[aot.SOURCES.index(file)]
                spec = importlib.util.spec_from_file_location(
                    "formcli_build_" + name.rsplit(".", 1)[1], source
                )
                assert spec is not None and spec.loader is not None
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
        else:
            module = importlib.import_module(name)
        modules[name] = module
    rollout = modules[aot.KERNELS["step_qps"][0]]
    if aot.load() is not None or not hasattr(rollout.step_qps, "py_func"):
        raise RuntimeError("the kernels' modules were imported from a build, not for numba's JIT")
    return modules


def _wrapper(name: str, dispatcher: Any, arity: int) -> Any:
    """A plain function of ``arity`` arguments that returns ``dispatcher``'s result."""
    args = ", ".join(f"a{i}" for i in range(arity))
    namespace = {"kernel": dispatcher}
    exec(f"def {name}({args}):\n    return kernel({args})\n", namespace)
    return namespace[name]


def _host_features() -> None:
    """Make numba's ahead-of-time code generation for ``cpu_name="host"`` take the host's
    features too, as its JIT does (by default it takes the CPU model's, which a virtual
    machine may not all have)."""
    from numba.core import codegen

    def features(self: Any) -> str:
        return codegen.get_host_cpu_features() if self._cpu_name == "host" else ""

    codegen.AOTCPUCodegen._customize_tm_features = features


def build(output: Path) -> Path:
    """Compile the extension into ``output`` (its file name, e.g. from setuptools'
    ``get_ext_fullpath``), with its record (:data:`formcli.compiled.aot.RECORD`); returns
    ``output``."""
    with tempfile.TemporaryDirectory(prefix="formcli-aot-") as cache:
        saved = {name: os.environ.get(name) for name in ("NUMBA_CACHE_DIR", "FORMCLI_AOT")}
        os.environ.setdefault("NUMBA_CACHE_DIR", cache)  # nothing of an older compile is linked
        try:
            return _build(output)
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value


def _build(output: Path) -> Path:
    sources = aot.source_paths()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numba.pycc is pending deprecation
        from numba.pycc import CC
    _host_features()
    modules = _kernel_modules(sources)
    known = _types()
    cc = CC("_aot", source_module=modules["formcli.model.rollout"])
    cc.target_cpu = "host"
    cc.output_dir, cc.output_file = str(output.parent), output.name
    for name, (module, args, result) in aot.KERNELS.items():
        dispatcher = getattr(modules[module], name)
        signature = _result_type(result, known)(*(known[a] for a in args))
        cc.export(name, signature)(_wrapper(name, dispatcher, len(args)))
    record = json.dumps(
        {"formcli_aot_record": 1, "sources": aot.source_digest(sources), "cpu": aot.cpu_features()}
    )
    assert record.encode().startswith(aot._RECORD_START)
    cc.export(aot.RECORD, known["str"]())(_constant(aot.RECORD, record))
    output.parent.mkdir(parents=True, exist_ok=True)
    cc.compile()
    return output


def _constant(name: str, value: str) -> Any:
    """A function of no arguments that returns ``value``."""
    namespace: dict[str, Any] = {}
    exec(f"def {name}():\n    return {value!r}\n", namespace)
    return namespace[name]


if __name__ == "__main__":
    from importlib.machinery import EXTENSION_SUFFIXES

    folder = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parents[1])
    print(build(folder / f"_aot{EXTENSION_SUFFIXES[0]}"))
