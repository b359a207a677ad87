"""Telling the user about numba's compilation of the solver and model kernels.

On a machine where numba's cache is empty (a fresh install, or a changed source file) the
first run compiles every kernel, which takes tens of seconds; later runs load them from the
cache in about a second. :class:`KernelWarmup` shows a spinner with what is happening while
the caller makes the solver and takes the first step, and then reports what really
happened (compiled or loaded, and how long it took), from numba's own cache statistics.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from typing import Any

from rich.console import Console

_PACKAGES = ("formcli",)  # its solvers install as formcli.solvers


def _dispatchers() -> Iterator[Any]:
    """The cached numba kernels of the modules of formcli (and its solvers) imported now."""
    try:
        from numba.core.dispatcher import Dispatcher
    except ImportError:  # numba is optional: pure Python, nothing to compile
        return
    sdn = sys.modules.get("formcli.solvers.sdn")
    if sdn is not None:  # its kernel module is imported at its first solve: look at it now
        sdn._kernel()
    for name, module in list(sys.modules.items()):
        if module is None or name.split(".")[0] not in _PACKAGES:
            continue
        for value in list(vars(module).values()):
            if isinstance(value, Dispatcher) and value.__module__ == name:
                yield value


def cache_state() -> str:
    """``"cold"`` when the kernels of some module have nothing in numba's cache (they will be
    compiled), ``"warm"`` when every module's have, ``"none"`` without numba kernels, and
    ``"unknown"`` when numba's cache cannot be read (its internals differ in this version).

    A warm index can still miss (another CPU, another signature): :meth:`KernelWarmup.report`
    says what really happened.
    """
    kernels = list(_dispatchers())
    if not kernels:
        return "none"
    # Per module: kernels called only from other kernels never get a cache entry of their
    # own, and a changed source file empties the entries of all its kernels. So a module is
    # cold when none of its kernels has an entry.
    cached: dict[str, bool] = {}
    try:
        for kernel in kernels:
            entry = bool(kernel._cache._cache_file._load_index())  # numba's internals, guarded
            cached[kernel.__module__] = cached.get(kernel.__module__, False) or entry
    except Exception:
        return "unknown"
    return "warm" if all(cached.values()) else "cold"


def _counts() -> tuple[int, int]:
    """Kernel signatures numba compiled, and loaded from its cache, in this process."""
    stats = [k.stats for k in _dispatchers()]
    return (
        sum(sum(s.cache_misses.values()) for s in stats),
        sum(sum(s.cache_hits.values()) for s in stats),
    )


_NOTICE = {
    "cold": "compiling solver kernels (first run only)",
    "warm": "loading solver kernels from numba's cache",
    "unknown": "compiling or loading solver kernels (slow on the first run only)",
}


class KernelWarmup:
    """A spinner (on a terminal) or one line (elsewhere) while the kernels are made ready.

    Use as a context manager; call :meth:`start` before making the solver and
    :meth:`finish` once the first step is done (``__exit__`` finishes too). Nothing is
    shown where nothing is compiled or loaded.

    Parameters
    ----------
    console : Console
        Where the notice goes (standard error, so that standard output stays clean).
    """

    def __init__(self, console: Console) -> None:
        self.console = console
        self.state = "none"
        self.seconds: float | None = None
        self.compiled: bool | None = None
        self.loaded: bool | None = None
        self._start: float | None = None
        self._counts = (0, 0)
        self._status: Any = None

    def __enter__(self) -> KernelWarmup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def start(self) -> KernelWarmup:
        """Look at numba's cache and show what is about to happen."""
        self.state = cache_state()
        self._counts = _counts() if self.state != "none" else (0, 0)
        self._start = time.perf_counter()
        notice = _NOTICE.get(self.state)
        if notice is None:
            return self
        if self.console.is_terminal:
            self._status = self.console.status(notice + "...")
            self._status.start()
        elif self.state != "warm":  # a pipe or CI log: say why nothing happens for a while
            self.console.print(notice + "...", highlight=False)
        return self

    def finish(self) -> None:
        """Stop the spinner and record what happened (once; later calls do nothing)."""
        if self._start is None or self.seconds is not None:
            return
        if self._status is not None:
            self._status.stop()
        self.seconds = time.perf_counter() - self._start
        if self.state != "none":
            misses, hits = _counts()
            self.compiled = misses > self._counts[0]
            self.loaded = hits > self._counts[1]

    def report(self) -> str | None:
        """What happened, for the run's summary; None when no kernel was compiled or loaded
        (none involved, or all already in memory in this process)."""
        if self.seconds is None or not (self.compiled or self.loaded):
            return None
        if self.compiled:
            return (
                f"solver kernels compiled in {self.seconds:.1f} s (first run on this machine; "
                "later runs load them from numba's cache); not in the solve times"
            )
        return (
            f"solver kernels loaded from numba's cache in {self.seconds:.2f} s; not in the "
            "solve times"
        )
