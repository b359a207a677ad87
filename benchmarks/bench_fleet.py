"""Fleets of up to 10,000 robots (issue 22, goal 2 and its share of goal 3), in one run.

    python benchmarks/bench_fleet.py             # about 5 minutes on 2 shared cores
    python benchmarks/bench_fleet.py --quick     # about 2 minutes: up to 3,000 robots
    python benchmarks/bench_fleet.py --json out.json
    python benchmarks/bench_fleet.py --glibc-defaults   # without keep_freed_memory
    python benchmarks/bench_fleet.py --floor     # 10 seconds: the 10-robot grid's step only
    python benchmarks/bench_fleet.py --constrained   # 20 seconds: followers off their slots

Grid formations of ``examples/make_grid_formation.py`` (a leader and ROWS x COLUMNS
followers in a two-level tree, the paper's controller, a straight line), written to a
temporary folder. Each fleet size runs in its own process (``--one``), so that its peak
memory is its own, and prints:

Times are CPU seconds of the process (``time.process_time``) beside the wall clock
(``time.perf_counter``): on 2 cores shared by several sessions the wall clock was 2-5 times
the CPU time. A reference loop (10 million Python additions) says how fast the machine is
during the run.

1. **Set-up**: read and validate the file (``read_scenario``), build the loop
   (``ClosedLoop``), the log's header and its writer (``run_info``, ``RunLogWriter``), the
   recorder; seconds, and seconds per 1,000 robots (linear: the same at every size).
   Target: <= 3 s at 10,000 robots.
2. **Per robot-step**: the recorded loop (``RunRecorder.step``: every QP, the plants, the
   log, the verdicts) for 2 steps after ``WARM`` (at least 30,000 robot-steps in all: 60
   steps of 100 robots a round), in ``ROUNDS`` rounds that run every size in turn, each in
   a process of its own (so every size's figures span the same minutes of the machine), the
   median round's CPU divided by robots x steps (and the fastest and slowest round's, and
   the ratio of the sizes within each round), and the part of it in the log's writer
   (``RunLogWriter.write_step``: encoding and writing the step). Target:
   <= 10 us, flat within 1.5x from 100 to 10,000 robots. With the defaults (the avoidance
   rows of ``safety.avoid_robots`` on), with ``safety.avoid_robots: false``, and with the
   defaults and the fleet log (``log: {layout: fleet}``: one message a step); the largest
   size of both logs also with a cProfile of the steps, its top functions by own time (in a
   run of its own, so that the figures are not the profiled run's). Each run first calls
   ``formcli.memory.keep_freed_memory()``, as ``formcli run`` does (``--glibc-defaults``:
   not, to measure what it saves). Beside them, the step of a 10-robot grid (``FLOOR``,
   fleet log, 3,000 steps) in ms: the cost of a step that does not grow with the robots,
   which the 100-robot figure carries ten times over; and where the constraints bind: the
   100-robot grid with every follower ``OFF_SLOTS`` from its slot (fleet log, its first
   ``CONSTRAINED_STEPS`` steps after ``WARM``), whose QPs iterate, use their slacks and
   are raised, against the same target.
3. **Read-back**: ``summarize_file`` (``inspect``, ``run``'s summary), the API's
   ``read_steps`` (a step at a time) and ``read_log`` (the API's ``read_run``, which holds
   every step) of a 1,000-robot log of S and 3 S steps, each in a new process: the
   peak memory Python allocates (``tracemalloc``); its growth per robot-step is what the
   read-back holds per step (``read_log`` returns arrays of about 30 numbers a robot-step).
   ``summarize_file`` keeps the solve times exactly up to 65,536 of them, then in a
   histogram of fixed size: S is long enough that both logs pass that.
4. **Limits**: ``scenario/limits.py``'s MAX_ROBOTS, MAX_FILE_BYTES and MAX_NODES beside the
   10,000-robot file's size.
5. **No regression** (goal 3): the 100-robot step of 2. against issue 22's 62 us before
   the safety rows; the paper's golden logs (``pytest tests/test_golden.py``, run here);
   start-up, ``formcli --help`` against ``python -c "import typer, rich"``, paired,
   medians. Target: <= 2x.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import cpu, load  # noqa: E402
from make_grid_formation import grid_formation  # noqa: E402

WARM = 3
"""Steps run before the timed ones (the first steps compile nothing but fill caches)."""

BLOCKS = 5
"""Blocks the timed steps are cut into: the per robot-step figures are the median of the
blocks' (each block's CPU over its steps), printed with the fastest and slowest block, so
that a few seconds of another process on the shared cores move the spread, not the
verdict; the mean over all steps stays in ``--json`` (``cpu_us_per_robot_step``). In the
per robot-step runs of 2. each block is a round of its own (``ROUNDS``)."""

ROUNDS = BLOCKS
"""Rounds of 2.'s runs: each round runs every fleet size once, in its own process, for one
block of steps, the sizes in turn (reversed every other round), so that every size's blocks
are spread over the same minutes. On these shared cores the same process's step moved by up
to 1.9x within a minute (10-robot blocks of the 1,001-robot grid: 10.1 to 19.7 us a
robot-step, in one run): sizes timed one after the other, minutes apart, compared one noise
level with another, which decided the flatness verdict."""

BEFORE_SAFETY_US = 62.0
"""The 100-robot grid's step, whole process with the log, before the safety rows (issue 22's
table: 20 us loop CPU, 62 us whole): goal 3's no-regression mark (us per robot-step)."""

GRIDS = {9: (3, 3), 100: (10, 10), 1000: (25, 40), 3000: (50, 60), 10000: (99, 101)}
"""Fleet size -> rows, columns of the grid (with the leader, 9,999 followers make 10,000)."""

FLOOR = 9
"""The grid whose step, fleet log, measures what a step costs that does not grow with the
robots (10 robots: the per-robot work is a tenth of the 100-robot grid's): at 100 robots
this cost alone is its milliseconds times 10 us a robot-step, which decides goal 2's
flatness there."""


GLIBC_DEFAULTS = "BENCH_FLEET_GLIBC_DEFAULTS"
"""Set (by ``--glibc-defaults``) in the runs' environment: they leave malloc's defaults."""

VARIANTS = ((True, "per_robot"), (False, "per_robot"), (True, "fleet"))
"""(safety.avoid_robots, log.layout) of the runs of every fleet size."""


def write_grid(
    folder: Path,
    followers: int,
    avoid: bool,
    duration: float,
    layout: str = "per_robot",
    off: float = 0.0,
) -> Path:
    rows, columns = GRIDS[followers]
    data = grid_formation(rows, columns, duration)
    for i, robot in enumerate(data["robots"][1:]):  # (``off`` m from the slot, all around)
        start = robot["initial_state"]
        start["x"] = round(start["x"] + off * math.cos(2.4 * i), 6)
        start["y"] = round(start["y"] + off * math.sin(2.4 * i), 6)
    if not avoid:
        data["safety"] = {"avoid_robots": False}
    if layout != "per_robot":
        data["log"] = {"layout": layout}
    suffix = ("" if avoid else "-noavoid") + ("" if layout == "per_robot" else f"-{layout}")
    suffix += f"-off{off:g}" if off else ""
    name = f"grid{followers}{suffix}"
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def one(path: Path, steps: int, profile: bool, blocks: int = BLOCKS) -> dict:
    """Set-up and steps of one scenario file, in this process: ``steps`` timed steps in
    ``blocks`` blocks."""
    from formcli.memory import keep_freed_memory

    kept = not os.environ.get(GLIBC_DEFAULTS) and keep_freed_memory()
    from formcli.log.epoch import run_epoch_ns
    from formcli.log.recording import RunRecorder
    from formcli.log.run_info import run_info
    from formcli.log.writer import RunLogWriter
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import read_scenario

    out = path.with_suffix(".mcap")
    out.unlink(missing_ok=True)
    marks = {}
    start, cpu_start = time.perf_counter(), time.process_time()
    file = read_scenario(path, check_solvers=True)
    marks["read"] = time.perf_counter() - start
    loop = ClosedLoop(file.scenario)
    marks["loop"] = time.perf_counter() - start
    info = run_info(file.scenario, file.text, file.path, loop, WARM + steps)
    writer = RunLogWriter(out, info, False, epoch_ns=run_epoch_ns())
    recorder = RunRecorder(loop, writer)
    marks["setup"] = time.perf_counter() - start
    marks["setup_cpu"] = time.process_time() - cpu_start
    for _ in range(WARM):
        recorder.step()
    writing = [0.0]  # CPU seconds in the log's writer (encoding and writing the step)
    write_step = writer.write_step

    def timed_write(record) -> None:
        begin = time.process_time()
        write_step(record)
        writing[0] += time.process_time() - begin

    writer.write_step = timed_write  # type: ignore[method-assign]
    profiler = cProfile.Profile() if profile else None
    if profiler is not None:
        profiler.enable()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    begin, cpu_begin = time.perf_counter(), time.process_time()
    times = []  # CPU seconds of each block of steps (``blocks``, as even as they divide)
    for size in (len(b) for b in _split_steps(steps, blocks)):
        block_begin = time.process_time()
        for _ in range(size):
            recorder.step()
        times.append((time.process_time() - block_begin) / size)
    elapsed, cpu = time.perf_counter() - begin, time.process_time() - cpu_begin
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    if profiler is not None:
        profiler.disable()
    recorder.close("completed")
    robots = len(file.scenario.robots)
    row = {
        "robots": robots,
        "bytes": path.stat().st_size,
        "read_s": marks["read"],
        "loop_s": marks["loop"] - marks["read"],
        "setup_s": marks["setup"],
        "setup_cpu_s": marks["setup_cpu"],
        "us_per_robot_step": elapsed / steps / robots * 1e6,
        "cpu_us_per_robot_step": cpu / steps / robots * 1e6,
        "cpu_us_per_robot_step_blocks": [b / robots * 1e6 for b in times],
        "cpu_us_per_robot_step_median": statistics.median(times) / robots * 1e6,
        "log_cpu_us_per_robot_step": writing[0] / steps / robots * 1e6,
        "log": str(out),
        "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "kept_freed_memory": kept,
        "faults_per_step": faults / steps,
    }
    if profiler is not None:
        text = io.StringIO()
        stats = pstats.Stats(profiler, stream=text)
        stats.sort_stats("tottime").print_stats(12)
        lines = [ln for ln in text.getvalue().splitlines() if ln.strip()]
        start_at = next(i for i, ln in enumerate(lines) if "ncalls" in ln)
        row["profile"] = lines[start_at : start_at + 13]
        row["split_us"] = _split(stats, robots * steps)
    return row


def _split_steps(steps: int, blocks: int) -> list[range]:
    """``range(steps)`` cut into ``min(blocks, steps)`` consecutive blocks of sizes that
    differ by at most one."""
    count = min(blocks, steps)
    edges = [round(i * steps / count) for i in range(count + 1)]
    return [range(a, b) for a, b in zip(edges, edges[1:], strict=False)]


def _rounds(runs: list[dict]) -> dict:
    """One size's figures from its ``ROUNDS`` runs of one block each: the blocks are the
    rounds'; set-up the median round's; the means over all steps the rounds' means (their
    steps are as many); peak memory the largest."""
    row = dict(runs[-1])
    for key in ("read_s", "loop_s", "setup_s", "setup_cpu_s"):
        row[key] = statistics.median(r[key] for r in runs)
    for key in ("us_per_robot_step", "cpu_us_per_robot_step", "log_cpu_us_per_robot_step"):
        row[key] = statistics.fmean(r[key] for r in runs)
    row["faults_per_step"] = statistics.fmean(r["faults_per_step"] for r in runs)
    row["cpu_us_per_robot_step_blocks"] = blocks = [
        b for r in runs for b in r["cpu_us_per_robot_step_blocks"]
    ]
    row["cpu_us_per_robot_step_median"] = statistics.median(blocks)
    row["peak_mib"] = max(r["peak_mib"] for r in runs)
    row["kept_freed_memory"] = all(r["kept_freed_memory"] for r in runs)
    return row


def _paired_flatness(rows: dict, sizes: list[int], avoid: bool, layout: str) -> list[float]:
    """Per round, the largest of the sizes' blocks over the smallest (the sizes' blocks of one
    round ran within seconds of each other)."""
    blocks = [rows[(n, avoid, layout)]["cpu_us_per_robot_step_blocks"] for n in sizes]
    return [max(values) / min(values) for values in zip(*blocks, strict=True)]


def _split(stats: pstats.Stats, robot_steps: int) -> dict:
    """The profiled steps' CPU per robot-step (us) in three parts: the compiled kernels
    (``formcli._aot``'s functions, their own time: the QPs, the safety rows, the SDN, the
    plants), the log's writer (``RunLogWriter.write_step``, all it calls but those kernels)
    and the rest (the loop's and the verdicts' Python and numpy)."""
    table = stats.stats  # type: ignore[attr-defined]
    total = sum(entry[2] for entry in table.values())
    kernels = sum(entry[2] for key, entry in table.items() if "formcli._aot." in key[2])
    writer = sum(
        entry[3]
        for key, entry in table.items()
        if key[0].endswith(str(Path("log", "writer.py"))) and key[2] == "write_step"
    )
    scale = 1e6 / robot_steps
    return {
        "total": total * scale,
        "kernels": kernels * scale,
        "writer": writer * scale,
        "rest": (total - kernels - writer) * scale,
    }


def read_back(log: Path, how: str) -> dict:
    """Peak memory Python allocates (tracemalloc) reading ``log`` back in this process
    (``summarize``, ``steps`` or ``read``)."""
    import tracemalloc

    from formcli.api import read_steps
    from formcli.log.reader import read_log, summarize_file

    tracemalloc.start()
    start = time.perf_counter()
    if how == "summarize":
        summarize_file(log)
    elif how == "steps":
        for _ in read_steps(log):
            pass
    else:
        read_log(log)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return {"seconds": seconds, "peak_mib": peak / 2**20}


def reference_loop() -> float:
    """CPU seconds of a plain Python loop of 10 million additions: the machine's speed
    now (about 0.4 s on an idle core of this EPYC; shared cores under load take longer)."""
    start = time.process_time()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.process_time() - start


def _child(*args: object) -> dict:
    result = subprocess.run(
        [sys.executable, __file__, *map(str, args)], capture_output=True, text=True, check=False
    )
    if result.returncode:
        raise SystemExit(f"child {args} failed:\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.splitlines()[-1])


def _median_startup(repeats: int) -> dict:
    formcli = str(Path(sys.executable).with_name("formcli"))
    commands = {
        "formcli --help": [formcli, "--help"],
        "import typer, rich": [sys.executable, "-c", "import typer, rich"],
    }
    times: dict[str, list[float]] = {k: [] for k in commands}
    for i in range(repeats + 1):
        for name in list(commands)[:: 1 if i % 2 else -1]:
            start = time.perf_counter()
            subprocess.run(commands[name], capture_output=True, check=True)
            if i:  # the first pair warms the caches
                times[name].append(time.perf_counter() - start)
    return {k: statistics.median(v) for k, v in times.items()}


OFF_SLOTS = 0.5
"""How far (m) every follower of the constrained run's grid starts from its slot: its QPs'
rows bind (torque and speed limits, the safety rows and their slacks, penalties raised),
where the grid started on its slots solves nearly every QP in 0 iterations."""

CONSTRAINED_STEPS = 60
"""Steps of the constrained run timed (after ``WARM``): its first 3 s, while the followers
close on their slots, in ``BLOCKS`` blocks."""


def _constrained(folder: Path) -> dict:
    """The ``one`` run of the 100-robot grid with its followers ``OFF_SLOTS`` from their
    slots, fleet log."""
    path = write_grid(folder, 100, True, 10.0, "fleet", OFF_SLOTS)
    return _child("--one", path, CONSTRAINED_STEPS, 0)


def _constrained_line(row: dict) -> str:
    """What :func:`_constrained`'s run says, beside the 10 us target."""
    blocks = row["cpu_us_per_robot_step_blocks"]
    median = row["cpu_us_per_robot_step_median"]
    return (
        f"where the constraints bind ({row['robots']}-robot grid, followers {OFF_SLOTS:g} m "
        f"off their slots, fleet log, its first {CONSTRAINED_STEPS} steps after {WARM}): "
        f"{median:.1f} us [{min(blocks):.1f}-{max(blocks):.1f}]; <= 10 us: "
        f"{_verdict(median <= 10, f'{median / 10:.1f}x the target')}"
    )


def _floor(folder: Path) -> dict:
    """The ``one`` run of the ``FLOOR`` grid, fleet log, 3,000 steps."""
    return _child("--one", write_grid(folder, FLOOR, True, 10.0, "fleet"), 3000, 0)


def _floor_line(row: dict) -> str:
    """What :func:`_floor`'s run says: ms a step (median [fastest-slowest block]), and that
    cost spread over the 100-robot grid's robots."""
    step_ms = row["cpu_us_per_robot_step_median"] * row["robots"] / 1e3
    blocks = [b * row["robots"] / 1e3 for b in row["cpu_us_per_robot_step_blocks"]]
    return (
        f"what a step costs that does not grow with the robots ({row['robots']}-robot grid,"
        f" fleet log): {step_ms:.2f} ms a step [{min(blocks):.2f}-{max(blocks):.2f}], "
        f"{step_ms * 10:.1f} us a robot-step of the 100-robot grid's"
    )


def _verdict(ok: bool, distance: str = "") -> str:
    return "met" if ok else f"NOT met ({distance})"


def _label(avoid: bool, layout: str) -> str:
    return f"avoid_robots {str(avoid).lower():5s}, {layout:9s} log"


def _line(row: dict, avoid: bool, layout: str) -> str:
    return (
        f"  {row['robots']:6d} robots, {_label(avoid, layout)}: set-up "
        f"{row['setup_s']:6.2f} s wall / {row['setup_cpu_s']:6.2f} s CPU (read {row['read_s']:.2f},"
        f" loop {row['loop_s']:.2f}); {row['us_per_robot_step']:6.1f} us wall / "
        f"{row['cpu_us_per_robot_step']:6.1f} us CPU per robot-step (the log's writer "
        f"{row['log_cpu_us_per_robot_step']:5.1f}); peak {row['peak_mib']:.0f}"
        f" MiB; file {row['bytes'] / 2**20:.2f} MiB"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="up to 3,000 robots, fewer steps")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument(
        "--glibc-defaults", action="store_true", help="runs without keep_freed_memory()"
    )
    parser.add_argument(
        "--floor", action="store_true", help="only the step of the 10-robot grid (FLOOR)"
    )
    parser.add_argument(
        "--constrained",
        action="store_true",
        help="only the 100-robot grid with its followers off their slots",
    )
    parser.add_argument("--one", nargs=3, help=argparse.SUPPRESS)  # path steps profile
    parser.add_argument("--blocks", type=int, default=BLOCKS, help=argparse.SUPPRESS)
    parser.add_argument("--read", nargs=2, help=argparse.SUPPRESS)  # log how
    args = parser.parse_args()
    if args.one:
        one_run = one(Path(args.one[0]), int(args.one[1]), args.one[2] == "1", args.blocks)
        print(json.dumps(one_run))
        return
    if args.read:
        print(json.dumps(read_back(Path(args.read[0]), args.read[1])))
        return
    if args.glibc_defaults:
        os.environ[GLIBC_DEFAULTS] = "1"  # (the runs are child processes: they inherit it)
    if args.floor:
        with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
            print(_floor_line(_floor(Path(tmp))))
        return
    if args.constrained:
        with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
            print(_constrained_line(_constrained(Path(tmp))))
        return
    sizes = [100, 1000, 3000] if args.quick else [100, 1000, 10000]
    reference = reference_loop()
    print(f"machine: {cpu()}{load()}; reference loop {reference:.2f} s CPU (idle: about 0.4)")
    print(
        "malloc: "
        + ("glibc's defaults" if args.glibc_defaults else "keep_freed_memory(), as formcli run")
    )
    figures: dict = {"sizes": sizes, "reference_loop_s": reference}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        folder = Path(tmp)
        rows = {}
        for avoid, layout in VARIANTS:
            paths = {n: write_grid(folder, n, avoid, 10.0, layout) for n in sizes}
            # (at least 30,000 robot-steps timed: 3 steps of a 100-robot grid are noise; a
            # round's block at least 2 steps)
            counts = {n: max(2, 30000 // n // ROUNDS) for n in sizes}
            by_size: dict[int, list[dict]] = {n: [] for n in sizes}
            for turn in range(ROUNDS):
                for n in sizes if turn % 2 == 0 else sizes[::-1]:
                    by_size[n].append(_child("--one", paths[n], counts[n], 0, "--blocks", 1))
            for n in sizes:
                rows[(n, avoid, layout)] = row = _rounds(by_size[n])
                if avoid and n == sizes[-1]:  # (a run of its own: the profiler slows it)
                    row["profile"] = _child("--one", paths[n], counts[n] * ROUNDS, 1)["profile"]
                print(_line(row, avoid, layout), flush=True)
        figures["runs"] = [dict(v, avoid=k[1], layout=k[2]) for k, v in rows.items()]
        figures["floor"] = floor = _floor(folder)
        figures["constrained"] = constrained = _constrained(folder)
        big = rows[(sizes[-1], True, "per_robot")]

        print("\n1. set-up (read, validate, loop, log header, writer, recorder), CPU")
        per_k = [
            rows[(n, True, "per_robot")]["setup_cpu_s"]
            / rows[(n, True, "per_robot")]["robots"]
            * 1e3
            for n in sizes
        ]
        print(
            "   s per 1,000 robots: "
            + ", ".join(f"{n}: {v:.3f}" for n, v in zip(sizes, per_k, strict=True))
        )
        growth = per_k[-1] / per_k[1]
        print(
            f"   linear (s per 1,000 robots at {sizes[-1]} / at {sizes[1]}: {growth:.2f}, "
            f"target <= 1.5): {_verdict(growth <= 1.5, f'{growth:.2f}x')}"
        )
        at = big["setup_cpu_s"] * 10000 / big["robots"]
        scaled = f" (scaled from {big['robots']})" if sizes[-1] < 10000 else ""
        print(
            f"   at 10,000 robots{scaled}: {at:.2f} s CPU ({big['setup_s']:.2f} s wall), target"
            f" <= 3 s: {_verdict(at <= 3.0, f'{at / 3:.2f}x the target')}"
        )

        print(
            "\n2. per robot-step, recorded loop with the log, steady state (CPU; the median of"
            f" {ROUNDS} rounds' blocks of steps [fastest-slowest block]; the sizes' blocks of a"
            " round ran in turn, so their ratio in each round is paired in time)"
        )
        for avoid, layout in VARIANTS:
            runs = [rows[(n, avoid, layout)] for n in sizes]
            values = [r["cpu_us_per_robot_step_median"] for r in runs]
            spread = max(values) / min(values)
            worst = max(values)
            listed = ", ".join(
                f"{n}: {v:.1f} us [{min(r['cpu_us_per_robot_step_blocks']):.1f}-"
                f"{max(r['cpu_us_per_robot_step_blocks']):.1f}]"
                for n, v, r in zip(sizes, values, runs, strict=True)
            )
            print(
                f"   {_label(avoid, layout)}: {listed}; <= 10 us: "
                f"{_verdict(worst <= 10, f'{worst / 10:.1f}x the target')}; flat (max/min "
                f"{spread:.2f}, <= 1.5): {_verdict(spread <= 1.5, f'{spread:.2f}x')}"
            )
            paired = _paired_flatness(rows, sizes, avoid, layout)
            figures.setdefault("paired_flatness", {})[f"{avoid}-{layout}"] = paired
            print(
                f"     max/min of each round's blocks: median {statistics.median(paired):.2f}"
                f" [{min(paired):.2f}-{max(paired):.2f}]"
            )
        print("   " + _floor_line(floor))
        print("   " + _constrained_line(constrained))
        for avoid, layout in VARIANTS:
            values = [rows[(n, avoid, layout)]["log_cpu_us_per_robot_step"] for n in sizes]
            listed = ", ".join(f"{n}: {v:.1f} us" for n, v in zip(sizes, values, strict=True))
            print(f"   of which the log's writer, {_label(avoid, layout)}: {listed}")
        for layout in ("per_robot", "fleet"):
            profiled = rows[(sizes[-1], True, layout)]
            print(f"   profile of {profiled['robots']} robots' steps, {layout} log (own time):")
            for line in profiled.get("profile", []):
                print("     " + line[:150])
            split = profiled.get("split_us")
            if split:
                print(
                    f"     split (profiled, us a robot-step): {split['total']:.1f} = compiled "
                    f"kernels {split['kernels']:.1f} + the log's writer {split['writer']:.1f} + "
                    f"the loop's and verdicts' Python and numpy {split['rest']:.1f}; the kernels "
                    f"alone are {split['kernels'] / 10:.2f}x the 10 us target"
                )

        # (1,000 robots: the streamed summary's blocks are 16 steps, fewer than S; the summary
        # keeps solve times exactly up to reader.EXACT_VALUES (65,536 values, 0.5 MiB), then
        # in a histogram of fixed size: S steps of 1,001 robots hold more than that, so both
        # runs are past it and what grows with the steps shows)
        from formcli.log.reader import EXACT_VALUES

        short = EXACT_VALUES // 1001 + 5
        print(
            "\n3. read-back memory (tracemalloc peak): 1,000 robots logged for S and 3 S steps "
            f"(S = {short}: {short * 1001:,} solve times, past the {EXACT_VALUES:,} kept exactly)"
        )
        reads = {}
        for count in (short, 3 * short):
            path = write_grid(folder, 1000, True, duration=15.0)
            run = _child("--one", path, count, 0)
            for how in ("summarize", "steps", "read"):
                reads[(how, count)] = _child("--read", run["log"], how)
        robot_steps = 2 * short * rows[(1000, True, "per_robot")]["robots"]
        figures["read_back"] = {f"{k[0]}-{k[1]}": v for k, v in reads.items()}
        for how, what, bound in (
            ("summarize", "summarize_file (inspect, run's summary)", 0),
            ("steps", "read_steps (the API's read-back a step at a time)", 0),
            # (the arrays read_log returns take about 233 bytes a robot-step; while reading it
            # holds rows of them too, and the decoded messages took 1.5-1.9 KB before)
            ("read", "read_log (the API's read_run)", 700),
        ):
            a, b = reads[(how, short)], reads[(how, 3 * short)]
            per = (b["peak_mib"] - a["peak_mib"]) * 2**20 / robot_steps
            target = "none (streamed)" if bound == 0 else f"<= {bound} (3x its arrays)"
            print(
                f"   {what}: {a['peak_mib']:.1f} MiB ({short + WARM} steps) -> "
                f"{b['peak_mib']:.1f} MiB ({3 * short + WARM} steps): {per:.0f} bytes per "
                f"robot-step more, target {target}: "
                f"{_verdict(per <= max(bound, 20), f'{per:.0f} bytes')}"
            )

    print("\n4. limits (formcli/scenario/limits.py)")
    from formcli.scenario import limits

    big_file = big["bytes"] * 10000 / big["robots"]
    holds = limits.MAX_ROBOTS >= 10000 and limits.MAX_FILE_BYTES > big_file
    print(
        f"   MAX_ROBOTS {limits.MAX_ROBOTS:,}, MAX_FILE_BYTES {limits.MAX_FILE_BYTES / 2**20:.0f}"
        f" MiB (a 10,000-robot grid: {big_file / 2**20:.1f} MiB), MAX_NODES "
        f"{limits.MAX_NODES:,}: 10,000 robots fit: {_verdict(holds)}"
    )

    print("\n5. no regression (goal 3)")
    small = rows[(100, True, "per_robot")] if 100 in sizes else None
    if small is not None:
        us = small["cpu_us_per_robot_step_median"]
        print(
            f"   the 100-robot batched step, whole with the log: {us:.1f} us CPU per robot-step"
            " (median block),"
            f" target <= {BEFORE_SAFETY_US:g} us (issue 22's figure before the safety rows): "
            f"{_verdict(us <= BEFORE_SAFETY_US, f'{us / BEFORE_SAFETY_US:.2f}x')}"
        )
    golden = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-o", "addopts=", "-p", "no:cacheprovider"]
        + ["tests/test_golden.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    said = [ln for ln in golden.stdout.splitlines() if " passed" in ln or " failed" in ln]
    tail = said[-1].strip("= ") if said else f"exit code {golden.returncode}"
    print(
        f"   the paper's golden logs (pytest tests/test_golden.py): {tail}: "
        f"{_verdict(golden.returncode == 0, 'failed')}"
    )
    figures["golden_returncode"] = golden.returncode

    start = _median_startup(3 if args.quick else 7)
    print("   start-up:", end="")
    ratio = start["formcli --help"] / start["import typer, rich"]
    figures["startup"] = start
    print(
        f" formcli --help {start['formcli --help'] * 1000:.0f} ms, import typer, rich "
        f"{start['import typer, rich'] * 1000:.0f} ms: {ratio:.2f}x, target <= 2x: "
        f"{_verdict(ratio <= 2, f'{ratio:.2f}x')}"
    )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2, default=str))


if __name__ == "__main__":
    main()
