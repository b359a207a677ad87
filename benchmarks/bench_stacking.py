"""The step's stacking of R agents' arrays (their states, last torques and plans): read from
the rows the last step handed out (``closed_loop._HeldRows.stack``) against the list of R
small arrays stacked anew (``np.array([a.state for a in agents])``, as before), CPU µs per
robot and array, the best of 5 rounds of 20 calls.

    python benchmarks/bench_stacking.py
    python benchmarks/bench_stacking.py --sizes 100,10000
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formcli.loop.closed_loop import _STATE, _HeldRows


class _Holder:
    __slots__ = ("state",)

    def __init__(self, state: np.ndarray) -> None:
        self.state = state


def best_us(call, robots: int, calls: int = 20, rounds: int = 5) -> float:
    """The best round's CPU µs per call and robot."""
    times = []
    for _ in range(rounds):
        begin = time.process_time()
        for _ in range(calls):
            call()
        times.append(time.process_time() - begin)
    return min(times) / calls / robots * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="100,1000,10000")
    args = parser.parse_args()
    print("robots  stacked anew (us)  held rows (us)  ratio")
    for robots in map(int, args.sizes.split(",")):
        rows = _HeldRows(np.random.default_rng(0).random((robots, 5)))
        agents = [_Holder(row) for row in rows.rows]

        def anew(agents: list = agents) -> np.ndarray:
            return np.array([a.state for a in agents], dtype=float)

        def held(agents: list = agents, rows: _HeldRows = rows) -> np.ndarray:
            return _HeldRows.stack(list(map(_STATE, agents)), rows)

        assert np.array_equal(anew(), held())
        before, after = best_us(anew, robots), best_us(held, robots)
        print(f"{robots:6d}  {before:17.3f}  {after:14.3f}  {after / before:5.2f}")


if __name__ == "__main__":
    main()
