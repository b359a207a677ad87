"""The limits formcli puts on its input, in one place (docs/RELIABILITY.md lists them).

Each limit exists so that bad or hostile input ends with a clear error (exit 2) instead of
a hang, a crash or the machine's memory: a scenario file is read with a bound, parsed with a
bounded depth and node count, and a problem is refused before its first step when its QPs
could not be built or solved in reasonable memory and time.
"""

from __future__ import annotations

MAX_FILE_BYTES = 16 << 20
"""Largest scenario file read (1 MiB; ``scenarios/paper.yaml`` is about 3 KB). Files are read
with this bound, so a device or an endless stream is never read whole."""

MAX_NODES = 1_000_000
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

MAX_ROBOTS = 10_000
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

MAX_SEED = 2**63 - 1
"""Largest random seed (noise, disturbance, a sweep's draws and case seeds): seeds are
64-bit integers in the log and in a sweep's results."""

MAX_HORIZON = 10**12
"""Longest prediction horizon N (steps): a much shorter one is refused as too large to run
(by its memory and work, stated); this bound keeps N and the steps it looks at 64-bit
integers."""

MAX_SQP_ITERATIONS = 1000
"""Most QPs per control step (``mpc.sqp_iterations``)."""

ROBOT_RANGES = {
    "mass": (1e-3, 1e5),
    "wheel_radius": (1e-4, 10.0),
    "half_axle": (1e-4, 10.0),
    "inertia": (1e-9, 1e7),
}
"""Physical range of each robot constant (kg, m, m, kg·m²), nominal and plant alike: from a
1 g micro-robot with 0.1 mm wheels to a 100 t vehicle of 10 m wheels and axle (docs/SCENARIOS.md
says why). Outside them the model's gains under- or overflow double precision."""

R_RANGE = (1e-9, 1e9)
"""Range of each torque-increment weight ``mpc.R`` (1/(N·m)²): R keeps the QP strictly
convex, and its ratio to the pose weights sets the Hessian's conditioning."""

LIVE_SPEEDS = (1e-3, 1e3)
"""Smallest and largest ``run --live-speed`` (simulated s per wall s) besides 0 (no pacing):
at 1e-3 a step of 0.05 s is shown for 50 s; beyond these a pace is no use to a viewer, and
1e-300 overflowed the clock (a signal still ends a paced run within 1 s at any speed)."""
