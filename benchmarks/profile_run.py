"""Where ``formcli run SCENARIO``'s time goes, as one process: the CLI's import, the command's
phases (each with the imports it triggers), measured with ``time.perf_counter``.

    python benchmarks/profile_run.py                       # scenarios/paper.yaml
    python benchmarks/profile_run.py scenarios/offslot.yaml --repeats 5

Each repeat is a fresh process; medians are printed. The phases: reading and checking the
scenario with making the closed loop (``run`` before its first step, with the imports of
numpy, pydantic, the loop and the log), the steps (``cli._drive``: the loop and the log's
writing), the summary read back from the log (``log_reader.summarize_file``) and the printed
tables (``cli._print_summary``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import contextlib, io, json, sys, time
start = time.perf_counter()
import formcli.cli.main as cli
imported = time.perf_counter()
from formcli import log_reader
phases = {}
def timed(module, name, label):
    function = getattr(module, name)
    def call(*args, **kwargs):
        t = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            phases[label] = phases.get(label, 0.0) + time.perf_counter() - t
    setattr(module, name, call)
timed(cli, "_drive", "steps (loop and log)")
timed(log_reader, "summarize_file", "summary read back from the log")
timed(cli, "_print_summary", "tables printed")
from formcli.__main__ import main
sys.argv = ["formcli", "run", sys.argv[1], "--out", sys.argv[2], "--force"]
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    try:
        main()
    except SystemExit:
        pass
command = time.perf_counter() - imported
phases["scenario, loop set-up and their imports"] = command - sum(phases.values())
print(json.dumps({"import formcli.cli.main": imported - start, "run command": command, **phases}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "paper.yaml"))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        log = str(Path(folder) / "run.mcap")
        for _ in range(args.repeats):
            done = subprocess.run(
                [sys.executable, "-c", CHILD, args.scenario, log],
                capture_output=True,
                text=True,
                cwd=folder,  # (not ROOT: python -c would import the checkout's formcli/)
                check=True,
            )
            rows.append(json.loads(done.stdout.splitlines()[-1]))
    from formcli.compiled.aot import status

    print(f"formcli run {args.scenario}: median of {args.repeats} processes; kernels: {status()}")
    for name in rows[0]:
        values = [r[name] for r in rows]
        spread = f"[{min(values):.3f}-{max(values):.3f}]"
        print(f"  {name:<42} {statistics.median(values):6.3f} s {spread}")


if __name__ == "__main__":
    main()
