"""The SDN against DAQP on QPs whose constraints bind (issue 22, goal 1), per bin of active rows.

    python benchmarks/bench_active.py            # a few minutes on 2 shared cores
    python benchmarks/bench_active.py --quick    # fewer steps and repeats, well under a minute
    python benchmarks/bench_active.py --json out.json

**The QPs.** Every robot's QP of SDN-driven closed loops, recorded with ``ClosedLoop(...,
on_qp=...)`` and made as a user makes them (``QP(...)``, outside every timer), from
``scenarios/paper-tight.yaml`` (torque limits of +-0.12 N m), ``benchmarks/corridor5.yaml``
(soft output limits) and two scenarios with torque limits of +-0.2 N m, torque-increment
limits of +-0.05 N m and followers off their slots (``benchmarks/tight-offslot.yaml``,
``benchmarks/tight-diamond.yaml``); the safety gallery, whose QPs carry speed and turn-rate
limits, separation from the neighbours and clearance from obstacles, each group soft with its
slack (``scenarios/swap-wedge.yaml``, ``crossing-wedges.yaml``, ``column-obstacles.yaml``,
``wedge-moving-obstacle.yaml``, ``trail-column8.yaml``, ``doorway.yaml``) and
``benchmarks/antipodal-swap8.yaml`` (eight robots, each its own group, swapping to the
antipodes of a 4 m circle: many safety rows bind at once); and the generated hard set
(``tests/qp_cases.hard_set``: 8-40 variables, up to 120 rows, cond(W) up to 1e6). Each
scenario QP is put in a bin by its **active rows at the optimum**: the rows with a nonzero
multiplier in DAQP's cold answer (its final working set). The bins are printed twice: over
every scenario QP, and over the safety scenarios' QPs alone.

**The timing.** The SDN through its whole user API (``get_solver("sdn", atol=1e-7,
rtol=0).solve``, its result read) against ``daqp.solve`` called directly (its ``sense``
array made outside the timer). *Cold*: every QP from scratch. *Warm*: each QP started from
the same robot's previous answer, in the loop's order (SDN: ``warm_start``, the previous
``Result``; DAQP: the previous multipliers as ``dual_start``); the warm starts come from an
untimed pass, so every repeat does the same work. After that untimed pass, each QP is timed
``--repeats`` times, the SDN and DAQP interleaved QP by QP in alternating order, and each
solver's fastest repeat of the QP is its time (``time.perf_counter`` around the call). A
ratio is the SDN's time over DAQP's on the same QP, measured in the same run; per bin the
median and the 10th-90th percentiles of these ratios.

**Solved** means: the solver says so AND the primal and dual residuals of its answer are <=
1e-6 (``formcli.solvers.problem``); every answer is checked, cold and warm, and the SDN's
``x`` is compared with DAQP's.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from formcli.solvers import QP, dual_residual, get_solver, primal_residual  # noqa: E402
from machine import cpu, load  # noqa: E402
from qp_cases import hard_set  # noqa: E402

from formcli.compiled.aot import status as aot_status  # noqa: E402
from formcli.loop.closed_loop import ClosedLoop  # noqa: E402
from formcli.scenario import load_scenario  # noqa: E402

ACCURACY = 1e-6
SCENARIOS = (
    "scenarios/paper-tight.yaml",
    "benchmarks/corridor5.yaml",
    "benchmarks/tight-offslot.yaml",
    "benchmarks/tight-diamond.yaml",
    # the safety rows (speed and turn-rate limits, separation, obstacles), defaults throughout
    "scenarios/swap-wedge.yaml",
    "scenarios/crossing-wedges.yaml",
    "scenarios/column-obstacles.yaml",
    "scenarios/wedge-moving-obstacle.yaml",
    "scenarios/trail-column8.yaml",
    "scenarios/doorway.yaml",
    "benchmarks/antipodal-swap8.yaml",
)
BINS = ((0, 0, "0"), (1, 2, "1-2"), (3, 5, "3-5"), (6, 10, "6-10"), (11, 10**9, "> 10"))
SAFETY = SCENARIOS[4:]  # the scenarios whose QPs carry safety rows
GOAL_BINS = {"0", "1-2", "3-5", "6-10"}  # goal: SDN <= 1.0x DAQP, cold and warm
HARD_GOAL = 2.0  # goal on the generated hard set: SDN <= 2x DAQP (cold)


def record(path: str, max_steps: int) -> list[tuple[str, QP]]:
    """Every robot's QP of the SDN-driven closed loop of ``path``, in the loop's order, as
    (robot key, QP), each made by ``QP(...)`` (the loop's own are ``QP.trusted``)."""
    scenario, _ = load_scenario(ROOT / path)
    label = Path(path).stem
    qps: list[tuple[str, QP]] = []

    def keep(name: str, k: int, qp: QP, result: object) -> None:
        qps.append((f"{label}/{name}", QP(W=qp.W, c=qp.c, E=qp.E, l=qp.l, h=qp.h)))

    loop = ClosedLoop(scenario, solver="sdn", on_qp=keep)
    for _ in loop.run(min(scenario.simulation.steps, max_steps)):
        pass
    return qps


class SDN:
    """The SDN through its user API; ``solve`` -> (seconds, x, z, says solved, iterations)."""

    def __init__(self) -> None:
        self.solver = get_solver("sdn", atol=1e-7, rtol=0.0)

    def solve(self, qp: QP, start: object) -> tuple[float, np.ndarray, np.ndarray, bool, int]:
        t0 = time.perf_counter()
        r = self.solver.solve(qp, start)
        x, z, converged = r.x, r.z, r.converged  # (what a caller reads, inside the timer)
        seconds = time.perf_counter() - t0
        return seconds, x, z, converged, r.iterations

    @staticmethod
    def start_from(qp: QP, x: np.ndarray, z: np.ndarray, ok: bool) -> object:
        return _Start(x, z) if ok else None


class DAQP:
    """``daqp.solve`` called directly; ``solve`` -> (seconds, x, z, says solved, iterations)."""

    def __init__(self) -> None:
        import daqp

        self.daqp = daqp
        self.sense: dict[int, np.ndarray] = {}

    def solve(self, qp: QP, start: object) -> tuple[float, np.ndarray, np.ndarray, bool, int]:
        sense = self.sense.get(id(qp))
        if sense is None:
            sense = self.sense[id(qp)] = np.where(qp.l == qp.h, 5, 0).astype(np.int32)
        extra = {} if start is None else {"dual_start": start}
        t0 = time.perf_counter()
        x, _, flag, info = self.daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense, **extra)
        seconds = time.perf_counter() - t0
        lam = np.asarray(info["lam"], dtype=float)[: qp.p]
        return seconds, np.asarray(x, dtype=float), -lam, flag == 1, int(info["iterations"])

    @staticmethod
    def start_from(qp: QP, x: np.ndarray, z: np.ndarray, ok: bool) -> object:
        return -np.asarray(z, dtype=float)  # DAQP's own multipliers, as it returned them


class _Start:
    def __init__(self, x: np.ndarray, z: np.ndarray) -> None:
        self.x, self.z = x, z


def _accurate(qp: QP, x: np.ndarray, z: np.ndarray) -> bool:
    return primal_residual(qp, x) <= ACCURACY and dual_residual(qp, x, z) <= ACCURACY


def measure(qps: list[tuple[str, QP]], warm: bool, repeats: int) -> dict[str, dict]:
    """Per QP and solver: the fastest of ``repeats`` timed solves (s), the iterations, and
    whether the answer is solved (says so, residuals <= 1e-6), with its ``x``."""
    solvers = {"sdn": SDN(), "daqp": DAQP()}
    starts: dict[str, list[object]] = {name: [] for name in solvers}
    figures = {name: {"t": [], "it": [], "ok": [], "x": []} for name in solvers}
    for name, s in solvers.items():  # the untimed pass: the warm starts, the answers
        previous: dict[str, object] = {}
        for robot, qp in qps:
            start = previous.get(robot) if warm else None
            starts[name].append(start)
            _, x, z, says, it = s.solve(qp, start)
            ok = says and _accurate(qp, x, z)
            previous[robot] = s.start_from(qp, x, z, says)
            figures[name]["it"].append(it)
            figures[name]["ok"].append(ok)
            figures[name]["x"].append(x)
    best = {name: np.full(len(qps), np.inf) for name in solvers}
    order = list(solvers.items())
    for rep in range(repeats):
        for k, (_, qp) in enumerate(qps):
            for name, s in order if (k + rep) % 2 == 0 else order[::-1]:
                seconds, x, z, says, _ = s.solve(qp, starts[name][k])
                best[name][k] = min(best[name][k], seconds)
                if not (says and _accurate(qp, x, z)):
                    figures[name]["ok"][k] = False  # (a repeat is the same work: never)
    for name in solvers:
        figures[name]["t"] = best[name]
    return figures


def active_rows(qps: list[tuple[str, QP]], daqp_cold: dict) -> np.ndarray:
    """Rows with a nonzero multiplier in DAQP's cold answer, per QP."""
    import daqp

    counts = []
    for _, qp in qps:
        sense = np.where(qp.l == qp.h, 5, 0).astype(np.int32)
        _, _, _, info = daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense)
        counts.append(int(np.count_nonzero(np.asarray(info["lam"])[: qp.p])))
    return np.array(counts)


def _stats(values: np.ndarray) -> tuple[float, float, float]:
    return (
        float(np.median(values)),
        float(np.percentile(values, 10)),
        float(np.percentile(values, 90)),
    )


def summarise(mask: np.ndarray, cold: dict, warm: dict | None, qps: list) -> dict:
    """One row of the table: the QPs of ``mask``."""
    sel = np.flatnonzero(mask)
    row: dict[str, object] = {"qps": int(sel.size)}
    if sel.size == 0:
        return row
    for label, fig in (("cold", cold), ("warm", warm)):
        if fig is None:
            continue
        sdn, dq = fig["sdn"], fig["daqp"]
        ratio = sdn["t"][sel] / dq["t"][sel]
        row[label] = {
            "sdn_iterations_median": float(np.median(np.array(sdn["it"])[sel])),
            "sdn_iterations_max": int(np.max(np.array(sdn["it"])[sel])),
            "daqp_iterations_median": float(np.median(np.array(dq["it"])[sel])),
            "sdn_us_median": 1e6 * float(np.median(sdn["t"][sel])),
            "daqp_us_median": 1e6 * float(np.median(dq["t"][sel])),
            "ratio_median_p10_p90": _stats(ratio),
            "ratio_of_medians": float(np.median(sdn["t"][sel]) / np.median(dq["t"][sel])),
            "sdn_solved": float(np.mean(np.array(sdn["ok"])[sel])),
            "daqp_solved": float(np.mean(np.array(dq["ok"])[sel])),
            "x_max_difference": float(
                max(
                    np.max(np.abs(sdn["x"][k] - dq["x"][k]))
                    / max(1.0, float(np.max(np.abs(dq["x"][k]))))
                    for k in sel
                )
            ),
        }
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats per QP")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    repeats = args.repeats or (2 if args.quick else 3)
    max_steps = 100 if args.quick else 400
    hard_count = 40 if args.quick else 120
    print(
        f"machine: {cpu()}, {os.cpu_count()} cores{load()}; python "
        f"{platform.python_version()}, numpy {np.__version__}; kernels: {aot_status()}"
    )
    started = time.perf_counter()
    qps: list[tuple[str, QP]] = []
    for path in SCENARIOS:
        qps += record(path, max_steps)
    safety_labels = {Path(path).stem for path in SAFETY}
    safety = np.array([robot.split("/")[0] in safety_labels for robot, _ in qps])
    shapes = sorted({(qp.n, qp.p) for _, qp in qps})
    print(
        f"{len(qps)} QPs recorded from {', '.join(Path(p).name for p in SCENARIOS)} "
        f"(n {shapes[0][0]}-{shapes[-1][0]}, p {shapes[0][1]}-{shapes[-1][1]}); "
        f"{repeats} timed repeats per QP, the fastest kept"
    )
    cold = measure(qps, False, repeats)
    warm = measure(qps, True, repeats)
    active = active_rows(qps, cold["daqp"])
    rows = {}
    for lo, hi, label in BINS:
        rows[label] = summarise((active >= lo) & (active <= hi), cold, warm, qps)
    rows["all"] = summarise(np.ones(len(qps), bool), cold, warm, qps)
    safety_rows = {}
    for lo, hi, label in BINS:
        in_bin = (active >= lo) & (active <= hi) & safety
        safety_rows[label] = summarise(in_bin, cold, warm, qps)
    safety_rows["all"] = summarise(safety, cold, warm, qps)
    hard = [(f"q{i}", qp) for i, (_, qp) in enumerate(hard_set(hard_count))]
    hard_cold = measure(hard, False, repeats)
    hard_row = summarise(np.ones(len(hard), bool), hard_cold, None, hard)
    hard_row["shapes"] = "n 8-40, p 16-120"
    print("\nEvery scenario QP:")
    print_bins(rows)
    print(f"\nThe QPs with safety rows only ({', '.join(Path(p).name for p in SAFETY)}):")
    print_bins(safety_rows)
    print_hard(rows, safety_rows, hard_row, hard_count)
    print(f"(benchmark wall time {time.perf_counter() - started:.0f} s)")
    if args.json:
        figures = {
            "kernels": aot_status(),
            "bins": rows,
            "safety_bins": safety_rows,
            "hard_set": hard_row,
        }
        args.json.write_text(json.dumps(figures, indent=2))


def print_bins(rows: dict) -> None:
    """The table of one set's bins, each beside the goal."""
    print(
        "| active rows at the optimum | QPs | SDN iterations cold / warm (median, max) "
        "| DAQP iterations cold / warm | SDN / DAQP cold: median [p10-p90] "
        "| SDN / DAQP warm: median [p10-p90] | us cold SDN / DAQP | us warm SDN / DAQP "
        "| solved SDN / DAQP | goal |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, row in rows.items():
        if row["qps"] == 0:
            print(f"| {label} | 0 | | | | | | | | not populated |")
            continue
        c, w = row["cold"], row["warm"]
        rc, rw = c["ratio_median_p10_p90"], w["ratio_median_p10_p90"]
        solved = min(c["sdn_solved"], w["sdn_solved"])
        solved_daqp = min(c["daqp_solved"], w["daqp_solved"])
        goal = ""
        if label in GOAL_BINS:
            met = rc[0] <= 1.0 and rw[0] <= 1.0 and solved == 1.0
            goal = "met" if met else f"NOT met (cold {rc[0]:.2f}x, warm {rw[0]:.2f}x; <= 1.0x)"
        print(
            f"| {label} | {row['qps']} "
            f"| {c['sdn_iterations_median']:g} / {w['sdn_iterations_median']:g} "
            f"({c['sdn_iterations_max']}, {w['sdn_iterations_max']}) "
            f"| {c['daqp_iterations_median']:g} / {w['daqp_iterations_median']:g} "
            f"| {rc[0]:.2f} [{rc[1]:.2f}-{rc[2]:.2f}] | {rw[0]:.2f} [{rw[1]:.2f}-{rw[2]:.2f}] "
            f"| {c['sdn_us_median']:.1f} / {c['daqp_us_median']:.1f} "
            f"| {w['sdn_us_median']:.1f} / {w['daqp_us_median']:.1f} "
            f"| {solved:.1%} / {solved_daqp:.1%} | {goal} |"
        )


def print_hard(rows: dict, safety_rows: dict, hard: dict, hard_count: int) -> None:
    """The hard set's line beside its goal, and how far the SDN's x is from DAQP's."""
    c = hard["cold"]
    rc = c["ratio_median_p10_p90"]
    met = c["ratio_of_medians"] <= HARD_GOAL and c["sdn_solved"] == 1.0
    print(
        f"\ngenerated hard set ({hard_count} QPs, {hard['shapes']}), cold: SDN "
        f"{c['sdn_us_median']:.1f} us, DAQP {c['daqp_us_median']:.1f} us (medians): "
        f"{c['ratio_of_medians']:.2f}x; per-QP ratio {rc[0]:.2f} [{rc[1]:.2f}-{rc[2]:.2f}]; "
        f"iterations SDN {c['sdn_iterations_median']:g} (max {c['sdn_iterations_max']}), "
        f"DAQP {c['daqp_iterations_median']:g}; solved SDN {c['sdn_solved']:.1%}, DAQP "
        f"{c['daqp_solved']:.1%}; goal <= {HARD_GOAL:g}x: "
        f"{'met' if met else 'NOT met'}"
    )
    worst = max(
        max(r[k]["x_max_difference"] for k in ("cold", "warm"))
        for r in (*rows.values(), *safety_rows.values())
        if r["qps"]
    )
    print(
        f"largest difference of the SDN's x from DAQP's (relative to max(1, |x|)): "
        f"scenario QPs {worst:.1e}, hard set {c['x_max_difference']:.1e}"
    )


if __name__ == "__main__":
    main()
