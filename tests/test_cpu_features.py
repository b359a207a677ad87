"""The numerically sensitive tests again, under a second CPU-feature set.

numpy picks its SIMD kernels (AVX-512 ``arctan2``, ``cos``, ``sin``, ...) by the CPU it runs
on, and numba compiles for the host CPU: the same test can pass on one machine and fail on
another when it leans on the last bits. CI runs ``python -m pytest`` on one machine, so this
test runs the sensitive modules a second time in a subprocess with numpy's AVX-512 kernels
disabled (``NPY_DISABLE_CPU_FEATURES``) and numba compiling for a generic x86-64
(``NUMBA_CPU_NAME=generic``, which also drops the host's CPU features): on an AVX-512 machine
the suite then covers both kinds of CPU. numpy refuses (RuntimeError at import) to disable a
baseline feature, ignores with an ImportWarning a name it does not dispatch, and accepts a
dispatched one the CPU lacks (it is off anyway); the names are therefore taken from what this
numpy dispatches, and the subprocess is checked to run with them off.

numba's cache is keyed on the CPU name and features, so the subprocess compiles every kernel
once for the generic target (about 30 s on a loaded 2-core machine; later runs load it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from paths import ROOT

#: The modules whose results depend on floating-point details: the closed loop's one path
#: against the robot-by-robot loop, the golden logs, the loop itself and the MPC's QPs.
SENSITIVE = (
    "tests/loop/test_batched_step.py",
    "tests/test_golden.py",
    "tests/loop/test_closed_loop.py",
    "tests/model/test_mpc.py",
)
#: Not run again there: every shipped scenario in full (about a minute) asserts errors of
#: 0.05 m and 2 deg, which no CPU's last bits move; the sensitive comparisons of the same
#: loop are the golden logs' and the batched step's.
NOT_AGAIN = ("tests/loop/test_closed_loop.py::test_every_shipped_scenario_validates_and_runs",)
# The subprocess takes 10-40 s on a quiet 2-core machine (40 when numba compiles for the generic
# CPU) and past 85 s on one loaded by other work: the bound stops a hang, not a slow machine.
TIMEOUT_S = 300


def _dispatched() -> list[str]:
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core._multiarray_umath import __cpu_dispatch__
    return list(__cpu_dispatch__)


def _avx512_targets() -> list[str]:
    """numpy's dispatched AVX-512 targets: ``X86_V4 AVX512_ICL AVX512_SPR`` on numpy 2.4,
    ``AVX512F AVX512_SKX ...`` on older versions, none off x86."""
    return [f for f in _dispatched() if f == "X86_V4" or f.startswith("AVX512")]


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["NPY_DISABLE_CPU_FEATURES"] = " ".join(_avx512_targets())
    env["NUMBA_CPU_NAME"] = "generic"
    env.pop("NUMBA_CPU_FEATURES", None)  # numba's default for "generic": none
    return env


PROBE = """
import json
from numba.core import config
try:
    from numpy._core._multiarray_umath import __cpu_features__
except ImportError:
    from numpy.core._multiarray_umath import __cpu_features__
print(json.dumps({"features": __cpu_features__, "cpu": config.CPU_NAME,
                  "cpu_features": config.CPU_FEATURES}))
"""


def test_the_second_feature_set_is_in_force():
    probe = subprocess.run(
        [sys.executable, "-W", "error::ImportWarning", "-c", PROBE],
        env=_environment(),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    seen = json.loads(probe.stdout)
    assert seen["cpu"] == "generic" and seen["cpu_features"] == ""
    for feature in _avx512_targets():
        assert seen["features"][feature] is False, feature


@pytest.mark.skipif(
    os.environ.get("NUMBA_CPU_NAME") == "generic", reason="already the second feature set"
)
def test_sensitive_tests_pass_without_avx512_and_for_a_generic_cpu():
    command = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *SENSITIVE]
    command += [f"--deselect={test}" for test in NOT_AGAIN]
    run = subprocess.run(
        command,
        cwd=ROOT,
        env=_environment(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert run.returncode == 0, (
        f"{' '.join(command)} failed under NPY_DISABLE_CPU_FEATURES="
        f"{_environment()['NPY_DISABLE_CPU_FEATURES']!r} NUMBA_CPU_NAME=generic:\n"
        f"{run.stdout[-4000:]}\n{run.stderr[-2000:]}"
    )  # (pytest exits 0 only when tests were collected and all passed)
