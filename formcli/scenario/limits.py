"""The limits formcli puts on its input, in one place (docs/RELIABILITY.md lists them).

Each limit exists so that bad or hostile input ends with a clear error (exit 2) instead of
a hang, a crash or the machine's memory: a scenario file is read with a bound, parsed with a
bounded depth and node count, and a problem is refused before its first step when its QPs
could not be built or solved in reasonable memory and time.
"""

from __future__ import annotations

MAX_FILE_BYTES = 1 << 20
"""Largest scenario file read (1 MiB; ``scenarios/paper.yaml`` is about 3 KB). Files are read
with this bound, so a device or an endless stream is never read whole."""

MAX_NODES = 100_000
"""Most YAML nodes a scenario file may hold or expand to (aliases counted at every use)."""

MAX_DEPTH = 32
"""Most nodes on a path from the top of a scenario file to a value, the value included, with
aliases and merges expanded (a waypoint's coordinate is 5 deep: the file, leader_reference,
points, the point, the number)."""

MAX_STEPS = 10_000_000
"""Most control steps a scenario may ask for (duration / dt)."""

MIN_DT = 1e-9
"""Smallest sample time (s): the log stamps messages in whole nanoseconds, so a shorter step
would give several steps one log time."""

MAX_ROBOTS = 1000
"""Most robots in a scenario."""

MAX_QP_BYTES = 256 << 20
"""Largest memory one robot's QP and its prediction may take (256 MiB of float64 arrays)."""

MAX_STEP_FLOP = 2e10
"""Most floating-point operations one control step of every robot may take (20 GFLOP, about
10 s at :data:`FLOP_RATE`); a larger problem is refused, stating what it would need."""

MAX_DURATION = 1e9
"""Longest simulated duration (s, about 32 years): log times are 64-bit nanoseconds."""

MAX_CONDITION = 1e15
"""Largest condition number of a robot's first QP Hessian: beyond it, double precision
leaves the QP's answer without a correct digit and the SDN's Cholesky factorisation fails
(``not_strictly_convex``)."""

WARN_CONDITION = 1e10
"""Condition number of a robot's first QP Hessian above which ``validate`` and ``run`` warn
(``mpc.horizon``): solvers' answers lose about that many of double precision's 16 digits, and
at 1e10-1e11 OSQP's were off by 1e-2 (docs/COMPARE.md)."""

FLOP_RATE = 2e9
"""Floating-point operations per second assumed to state how long a step would take (one
core of a laptop running the compiled kernels; a faster machine divides the time)."""
