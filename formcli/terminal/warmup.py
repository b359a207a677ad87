"""Telling the user about numba's compilation of the solver and model kernels.

On a machine where numba's cache is empty (a fresh install, or a changed source file) the
first run compiles every kernel it uses, which takes seconds; later runs load them from the
cache in a fraction of a second. :class:`KernelWarmup` shows a spinner with what is happening
while the caller makes the solver and takes the first step, and then reports what really
happened (compiled or loaded, and how long it took), from numba's own cache statistics and
compile events.

When the SDN's kernel is not in numba's cache and a CPU is idle, :class:`KernelWarmup` has
a child process compile it into the cache (:class:`_BackgroundCompile`) while this process
reads the scenario and compiles the model's kernels; the SDN's first solve then loads it
from the cache. numba compiles one function at a time per process (a global lock), so a
thread would only wait for the same lock; a second process is the only way to compile two
at once (docs/PERFORMANCE.md, section 3).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

from rich.console import Console

_PACKAGES = ("formcli",)  # its solvers install as formcli.solvers


def _dispatchers() -> Iterator[Any]:
    """The cached numba kernels of the modules of formcli (and its solvers) imported now;
    none before numba is imported (the kernels compiled at install, ``formcli.compiled.aot``, never
    import it)."""
    if "numba" not in sys.modules:
        return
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


class _CompileClock:
    """Seconds numba spent compiling in this process since :meth:`start` (outermost compiles
    only: a kernel's callees compile while it is typed), from its ``numba:compile`` events."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._depth = 0
        self._since = 0.0
        self._listener: Any = None

    def start(self) -> None:
        """Listen from now on, if numba is imported (nothing compiles before it is)."""
        if self._listener is not None or "numba" not in sys.modules:
            return
        from numba.core import event

        clock = self

        class Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                if clock._depth == 0:
                    clock._since = time.perf_counter()
                clock._depth += 1

            def on_end(self, ev: Any) -> None:
                clock._depth -= 1
                if clock._depth == 0:
                    clock.seconds += time.perf_counter() - clock._since

        self._listener = Listener()
        event.register("numba:compile", self._listener)

    def stop(self) -> None:
        if self._listener is not None:
            from numba.core import event

            event.unregister("numba:compile", self._listener)
            self._listener = None


#: What the child process of :class:`_BackgroundCompile` runs, after taking this process's
#: ``sys.path`` (``python -c`` would put the working directory first: a checkout's
#: ``formcli/`` folder is not the installed package).
_CHILD = "from formcli.solvers.sdn import compile_kernel; compile_kernel()"


def _cores() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _background_wanted() -> bool:
    """``FORMCLI_BACKGROUND_COMPILE``: ``1`` always, ``0`` never; unset (or anything else),
    when a CPU is idle: at least two CPUs and a load average (last minute) below their number
    minus one. On a busy machine the child only competes with this process for the same
    CPU (measured on 2 shared CPUs at load 2-3: 1-3 s slower, 1 s more CPU time)."""
    wanted = os.environ.get("FORMCLI_BACKGROUND_COMPILE", "")
    if wanted in ("0", "1"):
        return wanted == "1"
    cores = _cores()
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # pragma: no cover - no load average (Windows)
        return cores >= 2
    return cores >= 2 and load < cores - 1


#: Seconds the SDN's first solve waits at most for the background compile (a compile takes
#: 4-5 s on 2 CPUs, tens of seconds on a loaded machine).
_CHILD_TIMEOUT = 300.0


class _BackgroundCompile:
    """The SDN's kernel compiled into numba's cache by a child process.

    Started only when the kernel is neither in memory nor in numba's cache. The kernel's
    dispatcher is made to wait for the child before it looks at the cache for the first time
    (so this process never compiles it at the same time, and a run that does not use the
    SDN never waits); when the child fails, this process compiles the kernel itself, as
    without it.
    """

    def __init__(self, process: subprocess.Popen, cache: Any) -> None:
        self.process = process
        self.waited = 0.0  # s this process waited for the child
        self._cache = cache

    @classmethod
    def start(cls) -> _BackgroundCompile | None:
        if "numba" not in sys.modules or "formcli" not in _PACKAGES:
            return None
        if not _background_wanted():
            return None
        try:  # numba's internals, guarded as in cache_state
            from formcli.solvers import sdn_kernel

            dispatcher = sdn_kernel._implicit_batch
            cache = dispatcher._cache
            if dispatcher.overloads or cache._cache_file._load_index():
                return None  # in memory, or cached: nothing to compile
            load = cache.load_overload
        except Exception:
            return None
        try:
            process = subprocess.Popen(
                [sys.executable, "-c", f"import sys; sys.path[:] = {sys.path!r}; {_CHILD}"],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=os.environ.copy(),
            )
        except OSError:
            return None
        background = cls(process, cache)

        def load_after_the_child(*args: Any, **kwargs: Any) -> Any:
            background.wait()
            return load(*args, **kwargs)

        cache.load_overload = load_after_the_child
        return background

    def wait(self) -> None:
        """Wait for the child (once; at most :data:`_CHILD_TIMEOUT`, then it is stopped and
        this process compiles), then let the dispatcher read the cache as usual."""
        if "load_overload" in vars(self._cache):
            del self._cache.load_overload
        start = time.perf_counter()
        try:
            self.process.wait(timeout=_CHILD_TIMEOUT)
        except subprocess.TimeoutExpired:  # pragma: no cover - a child that hangs
            self.stop()
        self.waited += time.perf_counter() - start

    def stop(self) -> None:
        """End the child if it still runs (its cache writes are atomic: nothing is left
        half-written), and let the dispatcher read the cache as usual."""
        if "load_overload" in vars(self._cache):
            del self._cache.load_overload
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover - a child that ignores TERM
                self.process.kill()
                self.process.wait()

    @property
    def used(self) -> bool:
        """The SDN's kernel was asked for since the child started (its first solve waited,
        or the child was stopped)."""
        return "load_overload" not in vars(self._cache)

    @property
    def compiled(self) -> bool:
        """The child compiled the kernel into the cache."""
        return self.process.poll() == 0


def step_kernel_samples() -> list[tuple[Any, tuple]]:
    """The closed loop's per-step kernels other than the QP's and the solver's, each with
    arguments of the types ``ClosedLoop.step`` calls it with (only their types matter).

    :meth:`KernelWarmup.start` compiles them while the SDN's kernel compiles in the
    background; ``tests/terminal/test_warmup.py`` checks that a step of the closed loop calls them
    with no other types (which would only cost a compile at the first step).
    """
    import numpy as np

    from formcli.model import formation, rollout

    states, poses, consts, torques = (
        np.zeros((2, 5)),
        np.zeros((2, 3)),
        np.ones((2, 4)),
        np.zeros((2, 2)),
    )
    leaders, values = np.array([-1, 0], dtype=np.int64), np.zeros(2)
    out = np.zeros((2, 3, 3))
    return [
        (
            formation.step_references,
            (states, poses, leaders, values, values, 0.0, True, 0.05, out),
        ),
        (formation.step_measures, (states, leaders, 0.0)),
        (rollout.plant_steps, (consts, states, torques, 0.05)),
    ]


def _compile_step_kernels() -> None:
    """Compile (or load) :func:`step_kernel_samples`'s kernels for their sample types."""
    try:
        from numba import typeof

        for kernel, args in step_kernel_samples():
            kernel.compile(tuple(typeof(a) for a in args))
    except Exception:  # pragma: no cover - then the first step compiles them, as without it
        pass


_NOTICE = {
    "cold": "compiling solver kernels (first run only)",
    "warm": "loading solver kernels from numba's cache",
    "unknown": "compiling or loading solver kernels (slow on the first run only)",
}


class KernelWarmup:
    """A spinner (on a terminal) or one line (elsewhere) while the kernels are made ready.

    Use as a context manager, entered before the scenario is read; call :meth:`start`
    before making the solver and :meth:`finish` once the first step is done (``__exit__``
    finishes too, and ends the child process of a background compile that still runs).
    Nothing is shown where nothing is compiled or loaded. The time reported for a compile is
    the time this process spent compiling from ``__enter__`` on (reading the scenario builds
    a QP, which compiles the model's QP kernel) plus the time it waited for the background
    compile; for a load, the time from :meth:`start` to :meth:`finish`.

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
        self._counts: tuple[int, int] | None = None
        self._status: Any = None
        self._clock = _CompileClock()
        self._background: _BackgroundCompile | None = None

    def __enter__(self) -> KernelWarmup:
        self._clock.start()
        self._counts = _counts()
        self._background = _BackgroundCompile.start()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.finish()
        finally:  # (a signal inside finish must not leave the child compiling)
            if self._background is not None:
                self._background.stop()

    def start(self) -> KernelWarmup:
        """Look at numba's cache and show what is about to happen."""
        self._clock.start()
        self.state = cache_state()
        if self._background is not None and self.state != "none":
            self.state = "cold"  # the child compiles (and may have written the index already)
        if self._counts is None:  # not entered as a context manager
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
        if self._background is not None and self._background.process.poll() is None:
            _compile_step_kernels()  # while the child compiles the SDN's kernel
        return self

    def finish(self) -> None:
        """Stop the spinner and record what happened (once; later calls do nothing)."""
        if self._start is None or self.seconds is not None:
            return
        if self._status is not None:
            self._status.stop()
        self.seconds = time.perf_counter() - self._start
        self._clock.stop()
        background = self._background
        if background is not None and not background.used:
            # nothing solved with the SDN by now (the first step is done): another solver,
            # so its compile would only compete with the run, and it is not this run's
            background.stop()
            background = None
        if self.state != "none":
            misses, hits = _counts()
            self.compiled = misses > self._counts[0] or bool(background and background.compiled)
            self.loaded = hits > self._counts[1]
            if self.compiled:
                self.seconds = self._clock.seconds + (background.waited if background else 0.0)

    def report(self) -> str | None:
        """What happened, for the run's summary; None when no kernel was compiled or loaded
        (none involved, or all already in memory in this process)."""
        if self.seconds is None or not (self.compiled or self.loaded):
            return None
        if self.compiled:
            from formcli.compiled import aot

            why = "" if aot.load() else aot.status().removeprefix("just in time: ")
            why = why and f"; not compiled at install: {why}"
            return (
                f"solver kernels compiled in {self.seconds:.1f} s (first run on this machine; "
                f"later runs load them from numba's cache{why}); not in the solve times"
            )
        return (
            f"solver kernels loaded from numba's cache in {self.seconds:.2f} s; not in the "
            "solve times"
        )
