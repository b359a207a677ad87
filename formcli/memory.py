"""The process's allocator told to keep large freed blocks for reuse (glibc only).

A fleet's step makes and frees the same large arrays every step (the stacked QPs, their safety
rows, the SDN's outputs: about 6 MB a step at 1,000 robots). glibc's ``malloc`` serves blocks
above its mmap threshold (128 KiB at first, raised as blocks are freed) with fresh pages from
the kernel and returns them when they are freed, so every step page-faults its arrays in again
(about 2,000 faults a step at 1,000 robots). Raising the thresholds keeps those blocks in the
heap: the next step's arrays reuse them without a fault. The cost is memory the process keeps
after a step rather than giving back (bounded by ``trim_threshold``).

``formcli run`` and ``formcli compare`` call :func:`keep_freed_memory` before their loops; a
program of its own may call it too. ``formcli sweep`` does not: its cases run in Dask's
worker processes (which may be a user's own cluster), not in the CLI's. The numbers the loop
computes do not depend on it (only where arrays lie in memory changes).
"""

from __future__ import annotations

import os

MMAP_THRESHOLD = 256 * 2**20
"""Blocks up to this size (bytes) are served from the heap, not by fresh mappings."""

TRIM_THRESHOLD = 2**30
"""Free memory at the heap's top kept before the rest is returned to the kernel (bytes)."""

_GLIBC_ENV = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt's parameters (malloc.h)
_applied: list[bool] = []


def keep_freed_memory(
    mmap_threshold: int = MMAP_THRESHOLD, trim_threshold: int = TRIM_THRESHOLD
) -> bool:
    """Raise glibc's mmap and trim thresholds for this process, once.

    Parameters
    ----------
    mmap_threshold : int
        Bytes: blocks up to this size come from the heap (setting it ends glibc's dynamic
        threshold).
    trim_threshold : int
        Bytes of free memory at the heap's top that are kept rather than returned.

    Returns
    -------
    bool
        Whether the thresholds are set: False where the C library is not glibc, and where
        any of glibc's own ``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_`` or
        ``MALLOC_TOP_PAD_`` is set in the environment (the user's choice is left alone).
        Called again, returns the first call's answer and changes nothing.
    """
    if not _applied:
        _applied.append(_set(mmap_threshold, trim_threshold))
    return _applied[0]


def _set(mmap_threshold: int, trim_threshold: int) -> bool:
    if any(name in os.environ for name in _GLIBC_ENV):
        return False
    try:
        os.confstr("CS_GNU_LIBC_VERSION")
    except (AttributeError, ValueError, OSError):
        return False  # not glibc (macOS, Windows, musl)
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    # (the trim threshold first: setting the mmap threshold alone leaves the trim's dynamic)
    trimmed = mallopt(_M_TRIM_THRESHOLD, trim_threshold) == 1
    return trimmed and mallopt(_M_MMAP_THRESHOLD, mmap_threshold) == 1
