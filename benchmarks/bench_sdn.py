"""Benchmark the SDN against OSQP, ProxQP and DAQP on the QPs the closed loop meets.

    python benchmarks/bench_sdn.py                  # all sections (about 3 minutes)
    python benchmarks/bench_sdn.py --max-steps 100  # section 1 on the first 100 steps only
    python benchmarks/bench_sdn.py --json out.json  # also write the figures as JSON

Sections, all in one process:

1. **Per-QP time.** Each shipped scenario's closed loop (driven by the SDN; the paper scenario
   its variant with binding torque limits and the
   100-follower grid by default) is run once and every robot's QP is kept, in order.
   Each solver then solves the same sequence as an MPC user would run it: one solver instance
   per robot (OSQP keeps its set-up and updates it), each warm-started from its own previous
   answer, interleaved QP by QP with the solver order rotated, after one untimed warm-up pass
   over the whole sequence. The time is ``Result.solve_time`` (``time.perf_counter`` around
   the backend's set-up/update and solve, the same wrapper for every solver). Accuracy is the
   same for all: a QP counts as solved only if the solver says converged AND qpbenchmark's
   primal and dual residuals are <= 1e-6.
2. **Closed loop.** ``formcli run``'s work (closed loop + MCAP log written to a temporary
   file) on the paper scenario: simulated seconds per wall second.
3. **Many robots.** One control step of the grid scenario with 10, 30 and 100 followers
   (after 20 steps, so the warm starts are real): the batched SDN (``solve_batch``) against
   looping OSQP per robot (one warm instance per robot). Peak memory of the step from
   ``tracemalloc``.

JIT compile (or cache load) times are reported apart and never inside a solve's timer.
Shared machines are noisy: the figures that matter are the ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from formcli.solvers import (  # noqa: E402
    QP,
    SolverUnavailable,
    UnknownSolver,
    dual_residual,
    get_solver,
    primal_residual,
)
from formcli.solvers.sdn import compile_kernel  # noqa: E402
from machine import cpu  # noqa: E402
from make_grid_formation import grid_formation  # noqa: E402

from formcli.log.run_info import run_info  # noqa: E402
from formcli.log.writer import RunLogWriter  # noqa: E402
from formcli.loop.closed_loop import ClosedLoop  # noqa: E402
from formcli.records import RunSummary  # noqa: E402
from formcli.scenario import Scenario, load_scenario  # noqa: E402

ACCURACY = 1e-6
#: Options that make each backend stop at (or below) the common accuracy.
SOLVERS: dict[str, dict] = {
    "sdn": {"atol": 1e-7, "rtol": 0.0},
    "osqp": {"eps_abs": 1e-7, "eps_rel": 0.0, "polishing": False},
    "proxsuite": {"eps_abs": 1e-7},
    "daqp": {},
}


def collect_qps(scenario: Scenario, max_steps: int) -> dict[str, list[QP]]:
    """Every robot's QPs of the SDN-driven closed loop, in order (first ``max_steps``)."""
    qps: dict[str, list[QP]] = {}

    def keep(name: str, step: int, qp: QP, result: object) -> None:
        qps.setdefault(name, []).append(qp)

    steps = min(scenario.simulation.steps, max_steps)
    for _ in ClosedLoop(scenario, solver="sdn", on_qp=keep).run(steps):
        pass
    return qps


def make_solvers(names: list[str], robots: list[str]) -> dict[str, dict]:
    """One instance per robot per solver; skips solvers that are not installed."""
    found = {}
    for name in names:
        try:
            found[name] = {r: get_solver(name, **SOLVERS.get(name, {})) for r in robots}
        except (UnknownSolver, SolverUnavailable, TypeError) as exc:
            print(f"  skipping {name}: {exc}")
    return found


def time_per_qp(qps: dict[str, list[QP]], names: list[str]) -> dict[str, dict]:
    robots = list(qps)
    steps = len(qps[robots[0]])
    for_warmup = make_solvers(names, robots)
    names = list(for_warmup)
    _pass(qps, for_warmup, names, steps)  # compile, cache, touch every code path
    instances = make_solvers(names, robots)
    return _pass(qps, instances, names, steps)


def _pass(qps: dict, instances: dict, names: list[str], steps: int) -> dict[str, dict]:
    times = {n: [] for n in names}
    solved = {n: 0 for n in names}
    converged = {n: 0 for n in names}
    last = {n: {r: None for r in qps} for n in names}
    for k in range(steps):
        for robot, sequence in qps.items():
            qp = sequence[k]
            shift = (k + len(times[names[0]])) % len(names)
            for name in names[shift:] + names[:shift]:
                result = instances[name][robot].solve(qp, warm_start=last[name][robot])
                last[name][robot] = result if result.converged else None
                times[name].append(result.solve_time)
                converged[name] += result.converged
                accurate = (
                    primal_residual(qp, result.x) <= ACCURACY
                    and dual_residual(qp, result.x, result.z) <= ACCURACY
                )
                solved[name] += bool(result.converged and accurate)
    total = steps * len(qps)
    return {
        n: {
            "median_us": float(np.median(times[n]) * 1e6),
            "p99_us": float(np.percentile(times[n], 99) * 1e6),
            "converged_rate": converged[n] / total,
            "accurate_rate": solved[n] / total,
            "qps": total,
        }
        for n in names
    }


def closed_loop_real_time_factor(scenario: Scenario, text: str, repeat: int = 3) -> dict:
    info = run_info(scenario, text, Path("scenarios/paper.yaml"), ClosedLoop(scenario), 0)
    walls, loop_only = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            start = time.perf_counter()
            loop = ClosedLoop(scenario)
            with RunLogWriter(Path(tmp) / f"run{i}.mcap", info) as writer:
                for record in loop.run():
                    writer.write_step(record)
                writer.close(RunSummary("completed", scenario.simulation.steps))
            walls.append(time.perf_counter() - start)
            start = time.perf_counter()
            for _ in ClosedLoop(scenario).run():
                pass
            loop_only.append(time.perf_counter() - start)
    simulated = scenario.simulation.duration
    return {
        "simulated_s": simulated,
        "wall_s_median": float(np.median(walls)),
        "real_time_factor": simulated / float(np.median(walls)),
        "real_time_factor_without_logging": simulated / float(np.median(loop_only)),
    }


def many_robots(counts: tuple[int, ...], repeat: int = 20) -> list[dict]:
    rows = []
    for count in counts:
        columns = 10 if count >= 10 else count
        scenario = Scenario.model_validate(grid_formation(count // columns, columns, 2.0))
        loop = ClosedLoop(scenario)
        for _ in range(20):
            loop.step()
        references = loop.references()
        predictions = [
            a.controller.prepare(a.state, references[i, 1:]) for i, a in enumerate(loop.agents)
        ]
        qps = [p.qp for p in predictions]
        warm = [a.controller.last_result for a in loop.agents]
        sdn = get_solver("sdn", **SOLVERS["sdn"])
        osqp = [get_solver("osqp", **SOLVERS["osqp"]) for _ in qps]
        for solver, qp, ws in zip(osqp, qps, warm, strict=True):
            solver.solve(qp, ws)  # set-up, as the loop's instances would have it
        sdn.solve_batch(qps, warm)
        t_sdn, t_osqp = [], []
        for _ in range(repeat):
            start = time.perf_counter()
            batch = sdn.solve_batch(qps, warm)
            t_sdn.append(time.perf_counter() - start)
            start = time.perf_counter()
            looped = [s.solve(qp, ws) for s, qp, ws in zip(osqp, qps, warm, strict=True)]
            t_osqp.append(time.perf_counter() - start)
        assert all(r.converged for r in batch) and all(r.converged for r in looped)
        diff = max(float(np.max(np.abs(a.x - b.x))) for a, b in zip(batch, looped, strict=True))
        tracemalloc.start()
        sdn.solve_batch(qps, warm)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append(
            {
                "robots": len(qps),
                "sdn_batch_ms": float(np.median(t_sdn) * 1e3),
                "osqp_loop_ms": float(np.median(t_osqp) * 1e3),
                "speedup": float(np.median(t_osqp) / np.median(t_sdn)),
                "sdn_us_per_robot": float(np.median(t_sdn) / len(qps) * 1e6),
                "peak_memory_kib": peak / 1024,
                "max_input_diff": diff,
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.yaml"))
    parser.add_argument("--solvers", default="sdn,osqp,proxsuite,daqp")
    parser.add_argument(
        "--qp-scenarios",
        default="scenarios/paper.yaml,scenarios/paper-tight.yaml,scenarios/grid100.yaml",
        help="shipped scenarios whose QPs section 1 times",
    )
    parser.add_argument("--max-steps", type=int, default=400, help="per scenario, section 1")
    parser.add_argument("--robots", default="10,30,100")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    print(
        f"machine: {cpu()}, {os.cpu_count()} cores, python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )

    start = time.perf_counter()
    compile_s = compile_kernel()  # (the first SDN solve would do it, untimed)
    scenario, text = load_scenario(args.scenario)
    ClosedLoop(scenario).step()  # compiles the rollout kernel too
    print(
        f"JIT compile or cache load (SDN kernel {compile_s:.2f} s; all, first step "
        f"included): {time.perf_counter() - start:.2f} s"
    )

    per_qp = {}
    for path in args.qp_scenarios.split(","):
        path = str(ROOT / path) if not Path(path).is_absolute() else path
        qp_scenario, _ = load_scenario(path)
        qps = collect_qps(qp_scenario, args.max_steps)
        count = sum(map(len, qps.values()))
        print(
            f"\n1. per-QP time, {Path(path).name} (first {args.max_steps} steps at most): "
            f"{count} QPs, accuracy {ACCURACY:g} on primal and dual residuals"
        )
        rows = time_per_qp(qps, args.solvers.split(","))
        per_qp[Path(path).stem] = rows
        ref = rows["sdn"]["median_us"]
        print(
            f"  {'solver':<10} {'median us':>10} {'p99 us':>10} {'median / sdn':>13} "
            f"{'converged':>10} {'accurate':>9}"
        )
        for name, row in rows.items():
            print(
                f"  {name:<10} {row['median_us']:>10.1f} {row['p99_us']:>10.1f} "
                f"{row['median_us'] / ref:>13.2f} {row['converged_rate']:>10.1%} "
                f"{row['accurate_rate']:>9.1%}"
            )

    loop = closed_loop_real_time_factor(scenario, text)
    print(
        f"\n2. closed loop with logging: {loop['simulated_s']:.0f} s simulated in "
        f"{loop['wall_s_median']:.3f} s: {loop['real_time_factor']:.0f}x real time "
        f"({loop['real_time_factor_without_logging']:.0f}x without logging)"
    )

    counts = tuple(int(c) for c in args.robots.split(","))
    rows = many_robots(counts)
    print("\n3. one control step, grid scenario (batched SDN vs looping OSQP per robot);")
    print("   robots = followers + the leader, one QP each")
    print(
        f"  {'robots':>6} {'sdn batch ms':>13} {'osqp loop ms':>13} {'speedup':>8} "
        f"{'sdn us/robot':>13} {'peak KiB':>9}"
    )
    for row in rows:
        print(
            f"  {row['robots']:>6} {row['sdn_batch_ms']:>13.3f} {row['osqp_loop_ms']:>13.3f} "
            f"{row['speedup']:>8.1f} {row['sdn_us_per_robot']:>13.1f} "
            f"{row['peak_memory_kib']:>9.0f}"
        )
    if args.json:
        args.json.write_text(
            json.dumps({"per_qp": per_qp, "closed_loop": loop, "many_robots": rows}, indent=2)
        )


if __name__ == "__main__":
    main()
