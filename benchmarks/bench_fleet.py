"""Fleets of up to 10,000 robots (issue 22, goal 2 and its share of goal 3), in one run.

    python benchmarks/bench_fleet.py             # about 4 minutes on 2 shared cores
    python benchmarks/bench_fleet.py --quick     # about a minute: up to 3,000 robots
    python benchmarks/bench_fleet.py --json out.json

Grid formations of ``examples/make_grid_formation.py`` (a leader and ROWS x COLUMNS
followers in a two-level tree, the paper's controller, a straight line), written to a
temporary folder. Each fleet size runs in its own process (``--one``), so that its peak
memory is its own, and prints:

1. **Set-up**: read and validate the file (``read_scenario``), build the loop
   (``ClosedLoop``), the log's header and its writer (``run_info``, ``RunLogWriter``), the
   recorder; seconds, and seconds per 1,000 robots (linear: the same at every size).
   Target: <= 3 s at 10,000 robots.
2. **Per robot-step**: the recorded loop (``RunRecorder.step``: every QP, the plants, the
   log, the verdicts), wall time after ``WARM`` steps, divided by robots x steps. Target:
   <= 10 us, flat within 1.5x from 100 to 10,000 robots. With the defaults (the avoidance
   rows of ``safety.avoid_robots`` on) and with ``safety.avoid_robots: false``; the largest
   size also with a cProfile of the steps, its top functions by own time.
3. **Read-back**: ``summarize_file`` (``inspect``, ``run``'s summary) and ``read_log`` (the
   API's ``read_run``) of one log, each in a new process: peak memory (ru_maxrss) of the
   same fleet logged for S and 3 S steps; the growth per robot-step is the memory the
   read-back holds per step (``read_log`` returns arrays of ~35 numbers per robot-step:
   about 300 bytes).
4. **Limits**: ``scenario/limits.py``'s MAX_ROBOTS, MAX_FILE_BYTES and MAX_NODES beside the
   10,000-robot file's size and nodes.
5. **Start-up** (goal 3): ``formcli --help`` against ``python -c "import typer, rich"``,
   paired, medians. Target: <= 2x.

The golden logs (goal 3) are checked by ``pytest tests/test_golden.py``, the 100-robot
batched step by ``benchmarks/bench_speed.py`` (closed loop section).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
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

GRIDS = {100: (10, 10), 1000: (25, 40), 3000: (50, 60), 10000: (99, 101)}
"""Fleet size -> rows, columns of the grid (with the leader, 9,999 followers make 10,000)."""


def write_grid(folder: Path, followers: int, avoid: bool, duration: float) -> Path:
    rows, columns = GRIDS[followers]
    data = grid_formation(rows, columns, duration)
    if not avoid:
        data["safety"] = {"avoid_robots": False}
    path = folder / f"grid{followers}{'' if avoid else '-noavoid'}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def one(path: Path, steps: int, profile: bool) -> dict:
    """Set-up and steps of one scenario file, in this process."""
    from formcli.log.epoch import run_epoch_ns
    from formcli.log.recording import RunRecorder
    from formcli.log.run_info import run_info
    from formcli.log.writer import RunLogWriter
    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import read_scenario

    out = path.with_suffix(".mcap")
    out.unlink(missing_ok=True)
    marks = {}
    start = time.perf_counter()
    file = read_scenario(path, check_solvers=True)
    marks["read"] = time.perf_counter() - start
    loop = ClosedLoop(file.scenario)
    marks["loop"] = time.perf_counter() - start
    info = run_info(file.scenario, file.text, file.path, loop, WARM + steps)
    writer = RunLogWriter(out, info, False, epoch_ns=run_epoch_ns())
    recorder = RunRecorder(loop, writer)
    marks["setup"] = time.perf_counter() - start
    for _ in range(WARM):
        recorder.step()
    profiler = cProfile.Profile() if profile else None
    if profiler is not None:
        profiler.enable()
    begin = time.perf_counter()
    for _ in range(steps):
        recorder.step()
    elapsed = time.perf_counter() - begin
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
        "us_per_robot_step": elapsed / steps / robots * 1e6,
        "log": str(out),
        "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if profiler is not None:
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(12)
        lines = [ln for ln in text.getvalue().splitlines() if ln.strip()]
        start_at = next(i for i, ln in enumerate(lines) if "ncalls" in ln)
        row["profile"] = lines[start_at : start_at + 13]
    return row


def read_back(log: Path, how: str) -> dict:
    """Peak memory of reading ``log`` back in this process (``summarize`` or ``read``)."""
    from formcli.log.reader import read_log, summarize_file

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    if how == "summarize":
        summarize_file(log)
    else:
        read_log(log)
    return {
        "seconds": time.perf_counter() - start,
        "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "base_mib": base,
    }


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


def _verdict(ok: bool, distance: str = "") -> str:
    return "met" if ok else f"NOT met ({distance})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="up to 3,000 robots, fewer steps")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument("--one", nargs=3, help=argparse.SUPPRESS)  # path steps profile
    parser.add_argument("--read", nargs=2, help=argparse.SUPPRESS)  # log how
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(Path(args.one[0]), int(args.one[1]), args.one[2] == "1")))
        return
    if args.read:
        print(json.dumps(read_back(Path(args.read[0]), args.read[1])))
        return
    sizes = [100, 1000, 3000] if args.quick else [100, 1000, 10000]
    steps = 4 if args.quick else 6
    print(f"machine: {cpu()}{load()}")
    figures: dict = {"sizes": sizes}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        folder = Path(tmp)
        rows = {}
        for avoid in (True, False):
            for n in sizes:
                path = write_grid(folder, n, avoid, duration=10.0)
                profile = avoid and n == sizes[-1]
                rows[(n, avoid)] = row = _child("--one", path, steps, int(profile))
                print(
                    f"  {row['robots']:6d} robots, avoid_robots {str(avoid).lower():5s}: "
                    f"set-up {row['setup_s']:6.2f} s (read {row['read_s']:.2f}, loop "
                    f"{row['loop_s']:.2f}), {row['us_per_robot_step']:6.1f} us/robot-step, "
                    f"peak {row['peak_mib']:.0f} MiB, file {row['bytes'] / 1e6:.2f} MB",
                    flush=True,
                )
        figures["runs"] = [dict(v, avoid=k[1]) for k, v in rows.items()]
        big = rows[(sizes[-1], True)]
        small = rows[(sizes[0], True)]

        print("\n1. set-up (read, validate, loop, log header, writer)")
        per_k = [rows[(n, True)]["setup_s"] / rows[(n, True)]["robots"] * 1000 for n in sizes]
        print("   s per 1,000 robots: " + ", ".join(f"{n}: {v:.3f}" for n, v in zip(sizes, per_k)))
        growth = per_k[-1] / per_k[1]
        print(
            f"   linear (s per 1,000 robots at {sizes[-1]} / at {sizes[1]}: {growth:.2f}, "
            f"target <= 1.5): {_verdict(growth <= 1.5, f'{growth:.2f}x')}"
        )
        at = big["setup_s"] * 10000 / big["robots"]
        print(
            f"   at 10,000 robots{' (scaled from ' + str(big['robots']) + ')' if sizes[-1] < 10000 else ''}"
            f": {at:.2f} s, target <= 3 s: {_verdict(at <= 3.0, f'{at / 3:.2f}x the target')}"
        )

        print("\n2. per robot-step, recorded loop with the log, steady state")
        for avoid in (True, False):
            values = [rows[(n, avoid)]["us_per_robot_step"] for n in sizes]
            spread = max(values) / min(values)
            worst = max(values)
            print(
                f"   avoid_robots {str(avoid).lower():5s}: "
                + ", ".join(f"{n}: {v:.1f} us" for n, v in zip(sizes, values))
                + f"; <= 10 us: {_verdict(worst <= 10, f'{worst / 10:.1f}x the target')}"
                f"; flat (max/min {spread:.2f}, <= 1.5): {_verdict(spread <= 1.5)}"
            )
        print(f"   profile of {big['robots']} robots' steps (own time):")
        for line in big.get("profile", []):
            print("     " + line[:150])

        print("\n3. read-back memory: the same fleet logged for S and 3 S steps")
        n_read = sizes[1]
        reads = {}
        for count in (steps, 3 * steps):
            path = write_grid(folder, n_read, True, duration=10.0)
            run = _child("--one", path, count, 0)
            log = Path(run["log"])
            for how in ("summarize", "read"):
                reads[(how, count)] = _child("--read", log, how)
        robot_steps = 2 * steps * rows[(n_read, True)]["robots"]
        figures["read_back"] = {f"{k[0]}-{k[1]}": v for k, v in reads.items()}
        for how, what in (("summarize", "summarize_file (inspect, run)"), ("read", "read_log (API)")):
            a, b = reads[(how, steps)], reads[(how, 3 * steps)]
            per = (b["peak_mib"] - a["peak_mib"]) * 1024 * 1024 / robot_steps
            print(
                f"   {what}: peak {a['peak_mib']:.0f} MiB ({steps} steps) -> {b['peak_mib']:.0f}"
                f" MiB ({3 * steps} steps): {per:.0f} bytes per robot-step more; "
                f"{b['seconds']:.2f} s for {3 * steps + WARM} steps"
            )

    print("\n4. limits (formcli/scenario/limits.py)")
    from formcli.scenario import limits

    big_file = big["bytes"] * 10000 / big["robots"]
    print(
        f"   MAX_ROBOTS {limits.MAX_ROBOTS:,}, MAX_FILE_BYTES {limits.MAX_FILE_BYTES / 2**20:.0f}"
        f" MiB (a 10,000-robot grid: {big_file / 2**20:.1f} MiB), MAX_NODES {limits.MAX_NODES:,}"
        f": >= 10,000 robots: {_verdict(limits.MAX_ROBOTS >= 10000 and limits.MAX_FILE_BYTES > big_file)}"
    )

    print("\n5. start-up (goal 3)")
    start = _median_startup(3 if args.quick else 7)
    ratio = start["formcli --help"] / start["import typer, rich"]
    figures["startup"] = start
    print(
        f"   formcli --help {start['formcli --help'] * 1000:.0f} ms, import typer, rich "
        f"{start['import typer, rich'] * 1000:.0f} ms: {ratio:.2f}x, target <= 2x: "
        f"{_verdict(ratio <= 2, f'{ratio:.2f}x')}"
    )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2, default=str))


if __name__ == "__main__":
    main()
