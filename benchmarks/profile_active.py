"""Where a solve of a QP with active rows goes: the SDN's ``solve``, its compiled call alone,
and ``daqp.solve``, per bin of active rows, on the QPs of ``bench_active.py``.

    python benchmarks/profile_active.py

Up to 30 QPs per bin (every k-th of the bin), cold; each timed as the best of 15 rounds of 30
calls, the three interleaved QP by QP. Prints per bin the medians (us) and iterations: the
compiled call's time at 0 iterations is the SDN's fixed cost, ``solve`` minus the call is its
Python, and the slope against the iterations is the cost of one iteration.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_active  # noqa: E402
from formcli.solvers import get_solver  # noqa: E402
from formcli.solvers.problem import block_of  # noqa: E402


def main() -> None:
    import daqp
    from formcli.solvers import sdn

    solver = get_solver("sdn", atol=1e-7, rtol=0.0)
    qps = []
    for path in bench_active.SCENARIOS:
        qps += bench_active.record(path, 400)
    solver.solve(qps[0][1])  # the kernel loaded
    kernel = sdn._implicit_batch
    chosen: dict[str, list] = {label: [] for _, _, label in bench_active.BINS}
    for _, qp in qps:
        sense = np.where(qp.l == qp.h, 5, 0).astype(np.int32)
        _, _, _, info = daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense)
        active = int(np.count_nonzero(np.asarray(info["lam"])[: qp.p]))
        for lo, hi, label in bench_active.BINS:
            if lo <= active <= hi:
                chosen[label].append((qp, sense, int(info["iterations"])))
    rows = []
    for label, found in chosen.items():
        for qp, sense, daqp_it in found[:: max(1, len(found) // 30)][:30]:
            block = block_of(qp.W, qp.c, qp.E, qp.l, qp.h)
            out = np.empty(qp.n + qp.p + 7)
            kernel(block, qp.n, qp.p, np.zeros(0), 1e-7, 0.0, 2000, 1e8, out)
            rows.append([label, qp, sense, block, out, daqp_it, np.inf, np.inf, np.inf])
    cold = np.zeros(0)
    for _ in range(15):
        for row in rows:
            label, qp, sense, block, out = row[:5]
            t0 = time.perf_counter()
            for _ in range(30):
                kernel(block, qp.n, qp.p, cold, 1e-7, 0.0, 2000, 1e8, out)
            t1 = time.perf_counter()
            for _ in range(30):
                solver.solve(qp)
            t2 = time.perf_counter()
            for _ in range(30):
                daqp.solve(qp.W, qp.c, qp.E, qp.h, qp.l, sense)
            t3 = time.perf_counter()
            row[6] = min(row[6], (t1 - t0) / 30)
            row[7] = min(row[7], (t2 - t1) / 30)
            row[8] = min(row[8], (t3 - t2) / 30)
    print("bin   QPs  SDN compiled call | SDN solve | iterations | DAQP solve | iterations")
    for _, _, label in bench_active.BINS:
        mine = [r for r in rows if r[0] == label]
        if not mine:
            continue
        it = np.median([r[4][r[1].n + r[1].p] for r in mine])
        call, whole, dq = (1e6 * np.median([r[k] for r in mine]) for k in (6, 7, 8))
        daqp_it = np.median([r[5] for r in mine])
        print(
            f"{label:>5} {len(mine):>4} {call:>8.2f} us {whole:>13.2f} us {it:>8g} "
            f"{dq:>14.2f} us {daqp_it:>8g}"
        )


if __name__ == "__main__":
    main()
