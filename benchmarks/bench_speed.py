"""Speed where users feel it (issue 13), side by side in one run: per QP, start-up, first run,
closed loop.

    python benchmarks/bench_speed.py            # about 3-4 minutes on 2 shared cores
    python benchmarks/bench_speed.py --quick    # about a minute: fewer QPs and repeats
    python benchmarks/bench_speed.py --json out.json

1. **Per QP**, the SDN (``get_solver("sdn").solve``: the whole user API, its result object
   included) against DAQP (``daqp.solve``) and OSQP (``osqp.OSQP``) called directly, without
   formcli's wrappers, on the QPs of the shipped scenarios, of the five-robot corridor
   scenario ``benchmarks/corridor5.yaml`` (output limits) and of a generated set
   (``tests/qp_cases.hard_set``: 8-40 variables, up to 120 rows, equality rows, infinite
   bounds, cond(W) up to 1e6). *Cold*: every QP from scratch (OSQP set up for each).
   *Warm* (scenario QPs only): in the loop's order, each robot's solver warm-started from
   its own previous answer (SDN: ``warm_start``; DAQP: the previous multipliers as
   ``dual_start``; OSQP: one instance per robot, values updated, ``warm_start``). The
   scenario QPs are made by ``QP(...)``, as a user makes them. After an untimed pass the
   SDN and DAQP are interleaved QP by QP in alternating order, OSQP timed in its own pass
   (``time_qps``); ``time.perf_counter`` around the call only (DAQP's ``sense`` array and
   OSQP's sparse matrices are made outside the timer).
   A QP counts as solved only when the solver says so AND its primal and dual residuals
   are <= 1e-6 (``formcli.solvers.problem``).
2. **Start-up**: whole processes, paired and rotated, against ``python -c "import typer,
   rich"``: ``formcli --help``, ``validate``, ``schema``, ``solvers`` and ``formcli run
   scenarios/paper.yaml`` with the kernels the install compiled ahead of time
   (``formcli.compiled.aot``), and again with numba's JIT (``FORMCLI_AOT=0``) and a warm kernel
   cache;
   medians. Five floors beside them (``startup_floor.py``): a two-command typer app's
   ``--help``, numba's import with one kernel loaded from its cache, the libraries that read
   and check a scenario (typer, rich, pydantic, yaml, numpy: ``validate`` without the
   model's kernel), an entry-point group with ten versions printed as a rich table
   (``solvers``' libraries), and those of ``validate`` with the log's and a progress bar
   (``run``'s libraries). formcli's bytecode is compiled first (``compileall``), as an
   installed package's is: with ``PYTHONDONTWRITEBYTECODE`` set, a checkout would compile
   every module it imports from source at each start.
3. **First run**: ``formcli run scenarios/paper.yaml`` with an empty numba cache
   (``NUMBA_CACHE_DIR`` set to a new temporary directory): wall and CPU time (user +
   system, child processes included) and the compile time it prints, with the install's
   build, and with numba's JIT (``FORMCLI_AOT=0``) with the SDN's kernel compiled in a child
   process (the default) and in one process (``FORMCLI_BACKGROUND_COMPILE=0``), paired
   runs; the SDN's JIT compile alone; and the time the build adds to ``pip install``.
4. **Closed loop**: the paper and corridor scenarios through the Python API (no log):
   simulated seconds per wall second and wall time per robot-step.

Goals are ratios (they hold on any machine); the machine is printed with the figures.
QPs whose constraints bind, per bin of active rows: ``benchmarks/bench_active.py``.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from formcli.solvers import QP, dual_residual, get_solver, primal_residual  # noqa: E402
from machine import cpu, load  # noqa: E402
from qp_cases import hard_set  # noqa: E402

from formcli.compiled.aot import load as aot_load  # noqa: E402
from formcli.compiled.aot import status as aot_status  # noqa: E402
from formcli.loop.closed_loop import ClosedLoop  # noqa: E402
from formcli.scenario import load_scenario  # noqa: E402

ACCURACY = 1e-6
SCENARIOS = ("scenarios/paper.yaml", "scenarios/paper-tight.yaml", "benchmarks/corridor5.yaml")
PYTHON = sys.executable
FORMCLI = str(Path(sys.executable).with_name("formcli"))
BUILT = aot_load() is not None  # the kernels compiled at install (formcli.compiled.aot)
FLOOR = str(Path(__file__).resolve().with_name("startup_floor.py"))


# ----------------------------------------------------------------------------- 1. per QP


class Direct:
    """One solver called directly; ``solve(qp, robot, warm)`` returns ``(seconds, x, z,
    says_solved)``. Set-up outside the timer where the caller could keep it."""

    name = ""

    def solve(self, qp: QP, robot: str, warm: bool) -> tuple[float, np.ndarray, np.ndarray, bool]:
        raise NotImplementedError


class SDN(Direct):
    name = "sdn"

    def __init__(self) -> None:
        self.solver = get_solver("sdn", atol=1e-7, rtol=0.0)
        self.last: dict[str, object] = {}

    def solve(self, qp, robot, warm):
        previous = self.last.get(robot) if warm else None
        start = time.perf_counter()
        r = self.solver.solve(qp, previous)
        x, z, converged = r.x, r.z, r.converged  # (what a caller reads, inside the timer)
        seconds = time.perf_counter() - start
        self.last[robot] = r if converged else None
        return seconds, x, z, converged


class DAQP(Direct):
    name = "daqp"

    def __init__(self) -> None:
        import daqp

        self.daqp = daqp
        self.last: dict[str, np.ndarray] = {}

    def solve(self, qp, robot, warm):
        sense = np.where(qp.l == qp.h, 5, 0).astype(np.int32)
        extra = {}
        if warm and robot in self.last:
            extra["dual_start"] = self.last[robot]
        start = time.perf_counter()
        x, _, flag, info = self.daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense, **extra)
        seconds = time.perf_counter() - start
        lam = np.asarray(info["lam"], dtype=float)[: qp.p]
        self.last[robot] = lam
        return seconds, np.asarray(x, dtype=float), -lam, flag == 1


class OSQP(Direct):
    name = "osqp"
    SETTINGS = {"eps_abs": 1e-7, "eps_rel": 0.0, "polishing": False, "verbose": False}

    def __init__(self) -> None:
        import osqp
        import scipy.sparse as sp

        self.osqp, self.sp = osqp, sp
        self.instances: dict[str, object] = {}

    def solve(self, qp, robot, warm):
        sp = self.sp
        n, p = qp.n, qp.p
        iu = np.triu_indices(n)
        P = sp.csc_matrix((qp.W[iu], iu), shape=(n, n))  # dense patterns: values may change
        ia = np.indices((p, n)).reshape(2, -1)
        A = sp.csc_matrix((qp.E.reshape(-1), (ia[0], ia[1])), shape=(p, n))
        l, u = np.maximum(qp.l, -1e30), np.minimum(qp.h, 1e30)
        kept = self.instances.get(robot) if warm else None
        start = time.perf_counter()
        if kept is None or kept[1] != (n, p):
            solver = self.osqp.OSQP()
            solver.setup(P, qp.c, A, l, u, **self.SETTINGS)
        else:
            solver = kept[0]
            solver.update(q=qp.c, l=l, u=u, Px=P.data, Ax=A.data)
        r = solver.solve()
        seconds = time.perf_counter() - start
        if warm:
            self.instances[robot] = (solver, (n, p))
        x = np.asarray(r.x, dtype=float)
        z = -np.asarray(r.y, dtype=float)
        return seconds, x, z, r.info.status_val == 1


def make_solvers() -> list[Direct]:
    found = [SDN()]
    for cls in (DAQP, OSQP):
        try:
            found.append(cls())
        except ImportError as exc:
            print(f"  skipping {cls.name}: {exc}")
    return found


def scenario_qps(path: str, max_steps: int) -> list[tuple[str, QP]]:
    """Every robot's QP of the SDN-driven closed loop, in order: (robot, QP), each made as a
    user makes one (``QP(...)``, checked; the loop's own are ``QP.trusted``)."""
    scenario, _ = load_scenario(ROOT / path)
    qps: list[tuple[str, QP]] = []

    def keep(name: str, k: int, qp: QP, result: object) -> None:
        qps.append((name, QP(W=qp.W, c=qp.c, E=qp.E, l=qp.l, h=qp.h)))

    loop = ClosedLoop(scenario, solver="sdn", on_qp=keep)
    for _ in loop.run(min(scenario.simulation.steps, max_steps)):
        pass
    return qps


def time_qps(qps: list[tuple[str, QP]], warm: bool, solvers: list[Direct]) -> dict[str, dict]:
    """Median, p10, p90 (us) and solved rate of each solver on ``qps``.

    After an untimed pass, the SDN and DAQP (the goal's pair) are timed interleaved QP by
    QP, in alternating order, so that each follows the other and itself equally often;
    OSQP (30-100x slower, and its solve evicts the caches the next call needs) is timed in
    a pass of its own after them. (Interleaving all three in a rotation made the SDN
    follow OSQP for 2 of 3 QPs and DAQP for 1 of 3, which inflated the SDN's median.)
    """
    for s in solvers:  # untimed pass: caches, code paths, OSQP instances
        for robot, qp in qps:
            s.solve(qp, robot, warm)
    times = {s.name: [] for s in solvers}
    solved = {s.name: 0 for s in solvers}

    def run(s: Direct, robot: str, qp: QP) -> None:
        seconds, x, z, ok = s.solve(qp, robot, warm)
        times[s.name].append(seconds)
        accurate = primal_residual(qp, x) <= ACCURACY and dual_residual(qp, x, z) <= ACCURACY
        solved[s.name] += bool(ok and accurate)

    paired = [s for s in solvers if s.name in ("sdn", "daqp")]
    for k, (robot, qp) in enumerate(qps):
        for s in paired if k % 2 == 0 else paired[::-1]:
            run(s, robot, qp)
    for s in solvers:
        if s not in paired:
            for robot, qp in qps:
                run(s, robot, qp)
    return {
        name: {
            "median_us": 1e6 * float(np.median(t)),
            "p10_us": 1e6 * float(np.percentile(t, 10)),
            "p90_us": 1e6 * float(np.percentile(t, 90)),
            "solved_rate": solved[name] / len(qps),
        }
        for name, t in times.items()
    }


def per_qp(quick: bool) -> list[dict]:
    solvers = make_solvers()
    sets = []
    for path in SCENARIOS:
        qps = scenario_qps(path, 60 if quick else 400)
        sets.append((Path(path).name, qps, True))
    hard = [(f"q{i}", qp) for i, (_, qp) in enumerate(hard_set(30 if quick else 120))]
    sets.append(("generated hard set", hard, False))
    rows = []
    for label, qps, with_warm in sets:
        shapes = sorted({(qp.n, qp.p) for _, qp in qps})
        for warm in (False, True) if with_warm else (False,):
            figures = time_qps(qps, warm, solvers)
            rows.append(
                {
                    "set": label,
                    "qps": len(qps),
                    "shapes": f"n {shapes[0][0]}-{shapes[-1][0]}, p {shapes[0][1]}-{shapes[-1][1]}",
                    "start": "warm" if warm else "cold",
                    "solvers": figures,
                }
            )
    return rows


def print_per_qp(rows: list[dict]) -> None:
    print("\n1. per QP (us; median [p10, p90]; solved = says so and residuals <= 1e-6)")
    names = list(rows[0]["solvers"])
    header = f"  {'QPs':<34} {'start':<5}"
    for name in names:
        header += f" {name + ' median [p10-p90]':>24} {'solved':>7}"
    header += f" {'sdn/daqp':>9}"
    print(header)
    for row in rows:
        line = f"  {row['set'] + ' (' + str(row['qps']) + ')':<34} {row['start']:<5}"
        for name in names:
            f = row["solvers"][name]
            cell = f"{f['median_us']:.1f} [{f['p10_us']:.0f}-{f['p90_us']:.0f}]"
            line += f" {cell:>24} {f['solved_rate']:>7.1%}"
        if "daqp" in row["solvers"]:
            ratio = row["solvers"]["sdn"]["median_us"] / row["solvers"]["daqp"]["median_us"]
            row["sdn_over_daqp"] = ratio
            line += f" {ratio:>9.2f}"
        print(line)
        print(f"  {'':<34} {'':<5} ({row['shapes']})")


# ----------------------------------------------------------------------------- 2. start-up


def _wall(command: list[str], env: dict | None = None) -> float:
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, env=env, cwd=ROOT, check=False)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed: {done.stderr.decode()[-500:]}")
    return seconds


def startup(repeats: int, out_dir: Path) -> dict:
    log = str(out_dir / "paper.mcap")
    commands: dict[str, list[str]] = {
        "python -c 'import typer, rich'": [PYTHON, "-c", "import typer, rich"],
        # floors (startup_floor.py): typer's rich help alone; numba and one cached kernel;
        # the scenario's libraries (validate's, besides the kernel); solvers' libraries
        "floor: a typer app's --help": [PYTHON, FLOOR, "typer-help"],
        "floor: numba + one cached kernel": [PYTHON, FLOOR, "numba-kernel"],
        "floor: pydantic, yaml, numpy": [PYTHON, FLOOR, "scenario-libs"],
        "floor: entry points, a rich table": [PYTHON, FLOOR, "plugin-table"],
        "floor: run's libraries (log, progress)": [PYTHON, FLOOR, "run-libs"],
        "formcli --help": [FORMCLI, "--help"],
        "formcli validate paper.yaml": [FORMCLI, "validate", "scenarios/paper.yaml"],
        "formcli schema": [FORMCLI, "schema"],
        "formcli solvers": [FORMCLI, "solvers"],
        "formcli run paper.yaml (warm cache)": [
            FORMCLI,
            "run",
            "scenarios/paper.yaml",
            "--out",
            log,
            "--force",
        ],
    }
    jit = {"formcli run paper.yaml (JIT, warm cache)"}
    commands["formcli run paper.yaml (JIT, warm cache)"] = commands[
        "formcli run paper.yaml (warm cache)"
    ]
    jit_env = dict(os.environ, FORMCLI_AOT="0")
    for package in ("formcli", "solvers"):  # bytecode as installed (see the docstring)
        compileall.compile_dir(ROOT / package, quiet=1)
    _wall(commands["formcli run paper.yaml (warm cache)"])  # the kernel caches are warm
    _wall(commands["formcli run paper.yaml (JIT, warm cache)"], jit_env)
    _wall(commands["floor: numba + one cached kernel"])
    walls: dict[str, list[float]] = {name: [] for name in commands}
    names = list(commands)
    for k in range(repeats):
        shift = k % len(names)
        for name in names[shift:] + names[:shift]:
            walls[name].append(_wall(commands[name], jit_env if name in jit else None))
    reference = statistics.median(walls[names[0]])
    return {
        name: {
            "median_s": statistics.median(w),
            "min_s": min(w),
            "max_s": max(w),
            "ratio": statistics.median(w) / reference,
        }
        for name, w in walls.items()
    }


def print_startup(rows: dict, repeats: int) -> None:
    print(f"\n2. start-up, whole processes ({repeats} paired runs each; median [min-max] s)")
    for name, r in rows.items():
        goal = ""
        if name.startswith("formcli") and "run" not in name:
            goal = "goal <= 2x"
        elif name.startswith("formcli"):
            goal = "goal <= 5x"
        print(
            f"  {name:<38} {r['median_s']:>6.3f} [{r['min_s']:.3f}-{r['max_s']:.3f}]"
            f" {r['ratio']:>6.2f}x  {goal}"
        )


# ----------------------------------------------------------------------------- 3. first run


def _first(out_dir: Path, k: int, background: bool, jit: bool = True) -> dict:
    """One ``formcli run`` with an empty numba cache: wall and CPU seconds (user + system,
    its child processes included) and the compile time it prints; ``jit``: with
    ``FORMCLI_AOT=0`` (numba compiles the kernels), else with the install's build."""
    import re
    import resource

    with tempfile.TemporaryDirectory() as cache:
        env = dict(
            os.environ, NUMBA_CACHE_DIR=cache, FORMCLI_BACKGROUND_COMPILE=str(int(background))
        )
        env["FORMCLI_AOT"] = "0" if jit else "1"
        log = str(out_dir / f"first{k}.mcap")
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        done = subprocess.run(
            [FORMCLI, "run", "scenarios/paper.yaml", "--out", log, "--force"],
            capture_output=True,
            text=True,
            env=env,
            cwd=ROOT,
            check=False,
        )
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"formcli run failed: {done.stderr[-500:]}")
    said = re.search(r"kernels compiled in ([0-9.]+) s", done.stdout)
    return {
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "says_compiled_s": float(said.group(1)) if said else None,
    }


def first_run(repeats: int, out_dir: Path) -> dict:
    """Whole ``formcli run`` with an empty numba cache, with the SDN's kernel compiled in a
    child process (the default) and in one process (``FORMCLI_BACKGROUND_COMPILE=0``), runs
    paired and alternated; and the SDN's compile alone."""
    runs: dict[str, list[dict]] = {"ahead-of-time": [], "background": [], "one process": []}
    sdn = []
    for k in range(repeats):
        order = [True, False] if k % 2 == 0 else [False, True]
        if BUILT:
            runs["ahead-of-time"].append(_first(out_dir, k, True, jit=False))
        for background in order:
            runs["background" if background else "one process"].append(
                _first(out_dir, k, background)
            )
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, FORMCLI_AOT="0")
            code = "from formcli.solvers.sdn import compile_kernel; print(compile_kernel())"
            done = subprocess.run(  # (not in ROOT: python -c would import its formcli/ folder)
                [PYTHON, "-c", code], capture_output=True, env=env, cwd=cache, check=True
            )
            sdn.append(float(done.stdout.split()[-1]))

    def medians(rows: list[dict]) -> dict:
        said = [r["says_compiled_s"] for r in rows if r["says_compiled_s"] is not None]
        return {
            "wall_median_s": statistics.median(r["wall_s"] for r in rows),
            "wall_s": [r["wall_s"] for r in rows],
            "cpu_median_s": statistics.median(r["cpu_s"] for r in rows),
            "says_compiled_median_s": statistics.median(said) if said else None,
        }

    figures = {name: medians(rows) for name, rows in runs.items() if rows}
    figures["sdn_compile_median_s"] = statistics.median(sdn)
    figures["sdn_compile_s"] = sdn
    with tempfile.TemporaryDirectory() as folder:  # what `pip install` adds: the build
        start = time.perf_counter()
        subprocess.run(
            [PYTHON, "-m", "formcli.compiled.build", folder],
            capture_output=True,
            env=dict(os.environ, NUMBA_CACHE_DIR=folder),
            cwd=folder,
            check=True,
        )
        figures["aot_build_s"] = time.perf_counter() - start
    return figures


def print_first_run(first: dict) -> None:
    print(
        "\n3. first run, empty numba cache: `formcli run scenarios/paper.yaml` as a whole process"
        " (median [runs]; CPU = user + system, child processes included)"
    )
    labels = {
        "ahead-of-time": "the install's build (formcli._aot)",
        "background": "JIT (FORMCLI_AOT=0), SDN compiled in a child",
        "one process": "JIT (FORMCLI_AOT=0), one process",
    }
    for name, label in labels.items():
        if name not in first:
            print(f"  {label}: not measured ({aot_status()})")
            continue
        f = first[name]
        said = f["says_compiled_median_s"]
        print(
            f"  {label:<46} wall {f['wall_median_s']:5.1f} s "
            f"[{', '.join(f'{s:.1f}' for s in f['wall_s'])}], CPU {f['cpu_median_s']:.1f} s, "
            f"{'compiles nothing' if said is None else f'says compiled in {said:.1f} s'}; "
            "goal <= 5 s"
        )
    print(
        f"  JIT: the SDN kernel's compile alone {first['sdn_compile_median_s']:.1f} s "
        f"[{', '.join(f'{s:.1f}' for s in first['sdn_compile_s'])}]"
    )
    print(
        f"  the build that `pip install` makes (python -m formcli.compiled.build): "
        f"{first['aot_build_s']:.1f} s, once per install"
    )


# ----------------------------------------------------------------------------- 4. closed loop


def closed_loop(repeats: int) -> list[dict]:
    rows = []
    for path in ("scenarios/paper.yaml", "benchmarks/corridor5.yaml"):
        scenario, _ = load_scenario(ROOT / path)
        ClosedLoop(scenario).step()  # kernels loaded
        walls = []
        for _ in range(repeats):
            loop = ClosedLoop(scenario)
            start = time.perf_counter()
            for _ in loop.run():
                pass
            walls.append(time.perf_counter() - start)
        wall = statistics.median(walls)
        robot_steps = scenario.simulation.steps * len(scenario.robots)
        rows.append(
            {
                "scenario": Path(path).name,
                "robots": len(scenario.robots),
                "simulated_s": scenario.simulation.duration,
                "wall_s": wall,
                "wall_spread_s": [min(walls), max(walls)],
                "real_time_factor": scenario.simulation.duration / wall,
                "us_per_robot_step": 1e6 * wall / robot_steps,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer QPs and repeats (~1 min)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument(
        "--skip", default="", help="comma-separated sections to skip: qp,startup,first,loop"
    )
    args = parser.parse_args()
    skip = set(filter(None, args.skip.split(",")))
    print(
        f"machine: {cpu()}, {os.cpu_count()} cores{load()}; python "
        f"{platform.python_version()}, numpy {np.__version__}; kernels: {aot_status()}"
    )
    figures: dict[str, object] = {"kernels": aot_status()}
    if "qp" not in skip:
        figures["per_qp"] = rows = per_qp(args.quick)
        print_per_qp(rows)
        print("  goals: sdn/daqp <= 1.0 cold, <= 0.5 warm; 100 % solved")
    with tempfile.TemporaryDirectory() as tmp:
        if "startup" not in skip:
            repeats = 3 if args.quick else 7
            figures["startup"] = rows = startup(repeats, Path(tmp))
            print_startup(rows, repeats)
        if "first" not in skip:
            figures["first_run"] = first = first_run(1 if args.quick else 3, Path(tmp))
            print_first_run(first)
    if "loop" not in skip:
        figures["closed_loop"] = rows = closed_loop(3 if args.quick else 5)
        print("\n4. closed loop through the Python API (no log), median of runs")
        for r in rows:
            print(
                f"  {r['scenario']:<16} {r['robots']} robots: {r['simulated_s']:.1f} s simulated "
                f"in {r['wall_s']:.3f} s [{r['wall_spread_s'][0]:.3f}-"
                f"{r['wall_spread_s'][1]:.3f}]: {r['real_time_factor']:.0f}x real time, "
                f"{r['us_per_robot_step']:.1f} us per robot-step"
            )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
