"""A short run of the paper's experiment through the Python API (docs/API.md).

Prints each follower's final formation errors, the formation and safety verdicts and the solver
statistics. With ``--out DIR`` it also saves every robot's time series as ``DIR/paper.csv``
and a figure of the followers' distance errors as ``DIR/distance_errors.png``; without it,
nothing is written.

    python examples/api_quickstart.py [--steps 100] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import formcli

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100, help="control steps (default 100)")
    parser.add_argument("--out", type=Path, help="directory for the CSV and the figure")
    args = parser.parse_args(argv)

    run = formcli.run(PAPER, steps=args.steps)
    print(f"{run.scenario} / {run.solver}: {run.steps} steps of {run.dt} s, {run.status}")
    for name, (distance_m, angle_deg) in run.final_errors().items():
        print(f"  {name}: final errors {distance_m:+.2e} m and {angle_deg:+.2e} deg")
    for line in run.verdict_lines():  # the formation line, then the safety line
        print(line)
    stats = run.solver_stats
    print(
        f"solver: median {stats.solve_time_ms_median:.3f} ms per QP, at most "
        f"{stats.iterations_max} iterations, {stats.not_converged} QPs not converged"
    )

    if args.out is not None:
        import matplotlib

        matplotlib.use("Agg")  # files only, no window
        import matplotlib.pyplot as plt

        args.out.mkdir(parents=True, exist_ok=True)
        frame = run.frame()  # one row per robot and step
        frame.to_csv(args.out / "paper.csv", index=False)
        fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
        followers = frame[frame.robot.isin(run.followers)].groupby("robot")
        for i, (name, group) in enumerate(followers):
            # dashed over solid: mirror-image followers have the same distance error
            style = ["-", "--", ":", "-."][i % 4]
            ax.plot(group.time, group.distance_error * 1e3, style, label=name)
        ax.set(xlabel="time (s)", ylabel="distance error (mm)", title="Followers' distance errors")
        ax.legend()
        fig.savefig(args.out / "distance_errors.png", dpi=120)
        print(f"wrote {args.out / 'paper.csv'} and {args.out / 'distance_errors.png'}")


if __name__ == "__main__":
    main()
