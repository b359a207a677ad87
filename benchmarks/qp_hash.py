"""One hash of every QP the SDN solves and every answer of some closed loops: a change meant to
make the loop faster but not different shows the same hash before and after, on one machine.

    python benchmarks/qp_hash.py                   # grids of 30, 120 (+- obstacles), a chain
    python benchmarks/qp_hash.py FILE.yaml ...     # these scenarios instead
    python benchmarks/qp_hash.py --steps 20

Hashed (SHA-256), in order, for ``--steps`` steps of each scenario: every call of the SDN's
compiled batch kernel (the packed QPs, the warm starts, the output rows: x, z, iterations,
status, residuals) and every robot's record of the step (name, state, torque, reference,
formation measures, iterations, residual, safety slacks, status, converged, policy), then
the states after the last step; ``answers``, the records and states alone, the same when
only the way the QPs are grouped into kernel calls changed. Bit-exact, so only runs of the
same machine and numpy compare (docs/PERFORMANCE.md, "The step with less per-robot
Python"). To hash an older commit, run this file with that commit's tree first on
``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

from make_grid_formation import grid_formation  # noqa: E402

OBSTACLES = [
    {"type": "circle", "center": [0.6, 0.25], "radius": 0.2},
    {"type": "circle", "center": [-1.0, 1.0], "radius": 0.3},
]
"""Two circles in the grids' way (``with obstacles``)."""


def chain(robots: int) -> dict:
    """``robots`` in a column, each 1 m behind and following the one ahead (a chain
    ``robots - 1`` deep, ``scenarios/column6.yaml`` longer): solved level by level."""
    names = ["leader", *(f"c{i}" for i in range(1, robots))]
    return {
        "name": f"chain{robots}",
        "robots": [
            {"name": n, "initial_state": {"x": -float(i), "speed": 0.85}}
            for i, n in enumerate(names)
        ],
        "formation": {
            "followers": [
                {"name": n, "leader": names[i], "distance": 1.0, "angle_deg": 90.0}
                for i, n in enumerate(names[1:])
            ]
        },
        "leader_reference": {"type": "straight_quadratic"},
        "simulation": {"dt": 0.05, "duration": 20.0},
    }


def default_files(folder: Path) -> list[Path]:
    """The default cases: grids of 5 x 6 and 10 x 12 followers, without and with obstacles,
    and a chain of 13 robots."""
    paths = []
    for rows, columns in ((5, 6), (10, 12)):
        for obstacles in (False, True):
            data = grid_formation(rows, columns, 10.0)
            if obstacles:
                data["obstacles"] = OBSTACLES
            path = folder / f"grid{rows * columns}{'-obstacles' if obstacles else ''}.yaml"
            path.write_text(yaml.safe_dump(data, sort_keys=False))
            paths.append(path)
    path = folder / "chain13.yaml"
    path.write_text(yaml.safe_dump(chain(13), sort_keys=False))
    return [*paths, path]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--steps", type=int, default=12)
    args = parser.parse_args()

    from formcli.solvers import sdn

    from formcli.loop.closed_loop import ClosedLoop
    from formcli.scenario import read_scenario

    sdn.compile_kernel()
    kernel = sdn._implicit_batch
    digest = hashlib.sha256()
    answers = hashlib.sha256()  # (the records and states alone: not how the QPs were batched)
    calls = [0]

    def hashed(data, n, p, z0, atol, rtol, max_iter, dt0, out):  # noqa: ANN001, ANN202
        kernel(data, n, p, z0, atol, rtol, max_iter, dt0, out)
        calls[0] += 1
        for array in (np.asarray(data), np.asarray(z0), out, np.array([n, p])):
            digest.update(np.ascontiguousarray(array).tobytes())

    sdn._implicit_batch = hashed
    with tempfile.TemporaryDirectory() as folder:
        for path in args.files or default_files(Path(folder)):
            loop = ClosedLoop(read_scenario(path).scenario)
            digest.update(b"case")
            answers.update(b"case")
            for _ in range(args.steps):
                record = loop.step()
                for r in record.robots:
                    s = r.solve
                    numbers = [r.distance, r.desired_distance, r.angle, r.desired_angle]
                    numbers += [s.iterations, s.residual, s.speed_slack, s.turn_slack]
                    numbers += [s.robots_slack, s.obstacles_slack]
                    for d in (digest, answers):
                        d.update(r.name.encode())
                        d.update(np.concatenate([r.state, r.torque, r.reference, numbers]))
                        d.update(f"{s.status}{s.converged}{s.policy}".encode())
            for d in (digest, answers):
                d.update(np.array([a.state for a in loop.agents]).tobytes())
            levels = "by levels" if loop._fleet.levels is not None else "at once"
            robots = len(loop.agents)
            print(f"{path.name}: {robots} robots, solved {levels}; kernel calls {calls[0]}")
    print("hash", digest.hexdigest())
    print("answers", answers.hexdigest())


if __name__ == "__main__":
    main()
