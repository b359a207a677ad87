"""The step's handing out and stacking of R agents' arrays (their states, last torques and
plans): an array handed out as rows and stacked back (``formcli.model.held_rows``:
``HeldRows.hand_out`` then ``HeldRows.stacked``, one step's cycle) against R small arrays
given to R holders and stacked anew (``np.array([a.state for a in agents])``, as before the
rows were held) and against R row views given to them and stacked back as a copy of the
array after an identity check of each (the way before ``held_rows``), CPU µs per robot and
array, the best of 5 rounds of 20 cycles.

    python benchmarks/bench_stacking.py
    python benchmarks/bench_stacking.py --sizes 100,10000
"""

from __future__ import annotations

import argparse
import operator
import time

import numpy as np

from formcli.model.held_rows import HeldRow, HeldRows


class _Holder:
    __slots__ = ("state",)

    def __init__(self, state: np.ndarray) -> None:
        self.state = state


class _Held:
    state = HeldRow()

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
    print("robots  anew (us)  identity-checked views (us)  held rows (us)  held / anew")
    for robots in map(int, args.sizes.split(",")):
        array = np.random.default_rng(0).random((robots, 5))
        agents = [_Holder(row) for row in array]
        held_agents = [_Held(row) for row in array]
        rows = HeldRows(held_agents, "state")

        def anew(agents: list = agents, array: np.ndarray = array) -> np.ndarray:
            for agent, row in zip(agents, array, strict=True):
                agent.state = row
            return np.array([a.state for a in agents], dtype=float)

        def checked(agents: list = agents, array: np.ndarray = array) -> np.ndarray:
            views = list(array)
            for agent, row in zip(agents, views, strict=True):
                agent.state = row
            if all(map(operator.is_, [a.state for a in agents], views)):
                return array.copy()
            return np.array([a.state for a in agents], dtype=float)

        def held(rows: HeldRows = rows, array: np.ndarray = array) -> np.ndarray:
            rows.hand_out(array)
            return rows.stacked()

        assert np.array_equal(anew(), held()) and np.array_equal(checked(), held()) and rows.whole
        before, views, after = (
            best_us(anew, robots),
            best_us(checked, robots),
            best_us(held, robots),
        )
        print(f"{robots:6d}  {before:9.3f}  {views:27.3f}  {after:14.3f}  {after / before:11.2f}")


if __name__ == "__main__":
    main()
