"""Sweep throughput: 40 cases of the paper scenario on 1 and 2 local Dask workers, and the
per-case overhead of the sweep against running the same cases in one process.

    python benchmarks/bench_sweep.py [--repeats 2]

Two local clusters (1 and 2 worker processes) are started first and warmed up by one sweep
each. Then, in each repeat and in a rotated order: the cases one after another in this
process (``formcli.sweep.case.run_case``), and the sweep on each cluster
(``formcli.sweep.runner.run_sweep``, rows written to Parquet as ``formcli sweep`` does).
Each time is ``time.perf_counter`` around the cases only; the clusters' start-up is timed
apart. The best and the median of the repeats are reported (the machine is shared: read
the ratios).

- speed-up = sweep time on 1 worker / sweep time on 2 workers (goal >= 1.7 on 2 cores);
- overhead = sweep time on 1 worker / in-process time - 1 (goal <= 10 %), and the same
  ratio of CPU times (``time.process_time`` of every process involved), which the other
  users of a shared machine disturb much less than wall times.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq
import yaml

from formcli.sweep import RESULTS
from formcli.sweep.case import run_case, warm_up
from formcli.sweep.runner import connect, run_sweep
from formcli.sweep.spec import read_sweep

ROOT = Path(__file__).resolve().parents[1]
GRID = {
    "robots.follower1.initial_state.x": [-1.5, -1.3, -1.1, -0.9, -0.7, -0.5, -0.3, -0.1, 0.1, 0.3],
    "mpc.horizon": [15, 20, 25, 30],
}


def in_process(path: Path) -> tuple[float, float]:
    """The cases one after another in a fresh Python process without Dask (this process
    holds the clusters' clients, whose threads would share its interpreter), with the
    environment Dask gives its workers (one BLAS/OpenMP thread)."""
    import dask
    import distributed  # noqa: F401 - loads the distributed config

    environ = {k: str(v) for k, v in dask.config.get("distributed.nanny.pre-spawn-environ").items()}
    result = subprocess.run(
        [sys.executable, __file__, "--in-process", str(path)],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, **environ},
    )
    wall, cpu = result.stdout.split()[-2:]
    return float(wall), float(cpu)


def _in_process_main(path: Path) -> None:
    sweep = read_sweep(path)
    texts = [sweep.case_text(c) for c in sweep.cases]
    warm_up()
    run_case(0, texts[0])  # the first case's one-off costs (imports, caches)
    start, cpu = time.perf_counter(), time.process_time()
    for case, text in zip(sweep.cases, texts, strict=True):
        row = run_case(case.index, text)
        assert row["status"] == "completed", row["message"]
    print(time.perf_counter() - start, time.process_time() - cpu)


def on_cluster(client, sweep) -> tuple[float, float, float, float]:
    """``(sweep s, sum of the cases' own wall_s, workers' CPU s, this process's CPU s)`` of
    one sweep on ``client``'s cluster (this process holds the client and the local
    clusters' schedulers)."""
    workers = client.run(time.process_time)
    cpu = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        outcome = run_sweep(client, sweep, Path(tmp), [c.index for c in sweep.cases])
        cpu = time.process_time() - cpu
        after = client.run(time.process_time)
        worker_cpu = sum(after[w] - workers[w] for w in after)
        assert outcome.ran == len(sweep.cases) and not outcome.interrupted
        assert outcome.statuses["completed"] == len(sweep.cases), outcome.statuses
        walls = pq.read_table(Path(tmp) / RESULTS, columns=["wall_s"]).column(0).to_pylist()
    return outcome.elapsed_s, sum(walls), worker_cpu, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--in-process", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.in_process is not None:
        _in_process_main(args.in_process)
        return
    stack_tmp = tempfile.TemporaryDirectory()
    path = Path(stack_tmp.name) / "bench.yaml"
    body = {"scenario": str(ROOT / "scenarios" / "paper.yaml"), "grid": GRID}
    path.write_text(yaml.safe_dump(body))
    sweep = read_sweep(path)
    n = len(sweep.cases)
    print(f"{n} cases of scenarios/paper.yaml (400 steps each), {os.cpu_count()} cores")
    times: dict[str, list[float]] = {"in-process": [], "1 worker": [], "2 workers": []}
    busy: dict[str, list[float]] = {"1 worker": [], "2 workers": []}
    cpu: dict[str, list[float]] = {"in-process": [], "1 worker": [], "2 workers": []}
    client_cpu: dict[str, list[float]] = {"1 worker": [], "2 workers": []}
    with contextlib.ExitStack() as stack:
        start = time.perf_counter()
        clients = {"1 worker": stack.enter_context(connect(None, 1))}
        up1 = time.perf_counter() - start
        start = time.perf_counter()
        clients["2 workers"] = stack.enter_context(connect(None, 2))
        up2 = time.perf_counter() - start
        for client in clients.values():
            on_cluster(client, sweep)  # warm-up sweep: each worker's first cases
        runs = ["in-process", "1 worker", "2 workers"]
        for repeat in range(args.repeats):
            order = runs[repeat % 3 :] + runs[: repeat % 3]  # rotated: drifts of load spread
            line = []
            for name in order:
                if name == "in-process":
                    t, used = in_process(path)
                else:
                    t, wall, used, here = on_cluster(clients[name], sweep)
                    busy[name].append(wall)
                    client_cpu[name].append(here)
                times[name].append(t)
                cpu[name].append(used)
                line.append(f"{name} {t:.2f} s")
            print(f"repeat {repeat + 1}: " + "; ".join(line), flush=True)
    best = {name: min(values) for name, values in times.items()}
    median = {name: statistics.median(values) for name, values in times.items()}
    print()
    least = {name: min(values) for name, values in cpu.items()}
    print(
        "| run | wall, best (s) | wall, median (s) | per case, best (ms) | CPU of the "
        "cases' process(es), least (s) | CPU of the client and scheduler, least (s) |"
    )
    print("|---|---|---|---|---|---|")
    for name in runs:
        here = f"{min(client_cpu[name]):.2f}" if name in client_cpu else "-"
        print(
            f"| {name} | {best[name]:.2f} | {median[name]:.2f} | {1e3 * best[name] / n:.1f} "
            f"| {least[name]:.2f} | {here} |"
        )
    dispatch = [t - w for t, w in zip(times["1 worker"], busy["1 worker"], strict=True)]
    print()
    print(
        f"speed-up 2 vs 1 workers: {best['1 worker'] / best['2 workers']:.2f}x best, "
        f"{median['1 worker'] / median['2 workers']:.2f}x median (goal >= 1.7x)"
    )
    print(
        f"overhead of the sweep on 1 worker against one process: "
        f"{100 * (best['1 worker'] / best['in-process'] - 1):+.1f} % best, "
        f"{100 * (median['1 worker'] / median['in-process'] - 1):+.1f} % median (goal <= 10 %)"
    )
    alone = least["in-process"]
    with_client = least["1 worker"] + min(client_cpu["1 worker"])
    print(
        f"CPU time of the worker process on 1 worker against the single process: "
        f"{100 * (least['1 worker'] / alone - 1):+.1f} %; with the client and "
        f"scheduler: {100 * (with_client / alone - 1):+.1f} %"
    )
    print(
        f"of which the client and Dask between cases (1 worker's sweep time minus its cases' "
        f"own wall_s): {1e3 * statistics.median(dispatch) / n:.1f} ms per case, "
        f"{100 * statistics.median(dispatch) / best['in-process']:.1f} % of the in-process time"
    )
    print(
        f"cluster start-up and warm-up, not in the times: {up1:.1f} s (1 worker), "
        f"{up2:.1f} s (2 workers)"
    )


if __name__ == "__main__":
    main()
