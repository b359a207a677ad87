"""The kernels compiled ahead of time into ``formcli._aot`` while ``pip install`` builds the
package (``formcli/compiled/build.py``; everything else is in ``pyproject.toml``).

The extension is optional: without numba's ahead-of-time compiler or a C compiler, or with
``FORMCLI_AOT=0`` in the environment, the build goes on without it and numba compiles the
kernels just in time at the first run instead.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent


class BuildKernels(build_ext):
    """``build_ext`` for the one extension ``formcli._aot``, made by numba, not from C sources."""

    def build_extension(self, ext: Extension) -> None:
        Path(self.get_ext_fullpath(ext.name)).unlink(missing_ok=True)  # never an older build's
        if os.environ.get("FORMCLI_AOT", "") == "0":
            print("formcli: FORMCLI_AOT=0: kernels left to numba's JIT", file=sys.stderr)
            return
        sys.path.insert(0, str(ROOT))  # formcli's own modules, as this tree holds them
        start = time.perf_counter()
        try:
            from formcli.compiled.build import build

            build(Path(self.get_ext_fullpath(ext.name)))
        except Exception as exc:  # the install goes on: numba compiles them at the first run
            print(
                f"formcli: the kernels could not be compiled ahead of time ({exc!r}); numba "
                "will compile them just in time at the first run",
                file=sys.stderr,
            )
            return
        seconds = time.perf_counter() - start
        print(f"formcli: kernels compiled ahead of time in {seconds:.1f} s", file=sys.stderr)


setup(
    ext_modules=[Extension("formcli._aot", sources=[], optional=True)],
    cmdclass={"build_ext": BuildKernels},
)
