"""Where the first run's compile goes: every numba kernel and signature compiled by
``formcli run scenarios/paper.yaml`` with an empty numba cache, with its own compile time.

    python benchmarks/profile_compile.py                 # the paper run, fresh cache
    python benchmarks/profile_compile.py --scenario benchmarks/corridor5.yaml
    FORMCLI_BACKGROUND_COMPILE=0 python benchmarks/profile_compile.py   # every kernel here

Runs ``formcli run`` in a child process whose ``NUMBA_CACHE_DIR`` is a new empty directory,
with a listener on numba's ``numba:compile`` events. Per kernel and signature: the wall and
CPU time (``time.process_time``) of its compile *inclusive* of the kernels compiled while
typing it (a compiled callee is compiled first, on its own) and *exclusive* of them, and
when it started; then the whole process's wall and CPU time and the time before the first
compile (imports, reading the scenario). A kernel compiled by the background child process
(``formcli.terminal.warmup``) is not listed: ``FORMCLI_BACKGROUND_COMPILE=0`` compiles all
here. Wall
times on a shared machine are noisy: compare CPU times, or runs of the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
t0 = time.perf_counter(); c0 = time.process_time()
from numba.core import event

records, stack = [], []

class Listener(event.Listener):
    def on_start(self, ev):
        stack.append([time.perf_counter(), 0.0, time.process_time(), 0.0])

    def on_end(self, ev):
        start, inner, cpu_start, cpu_inner = stack.pop()
        seconds = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
        if stack:
            stack[-1][1] += seconds
            stack[-1][3] += cpu
        d = ev.data["dispatcher"]
        records.append({
            "kernel": f"{d.py_func.__module__}.{d.py_func.__qualname__}",
            "signature": ", ".join(str(a) for a in ev.data["args"]),
            "inclusive_s": seconds,
            "exclusive_s": seconds - inner,
            "inclusive_cpu_s": cpu,
            "exclusive_cpu_s": cpu - cpu_inner,
            "depth": len(stack),
            "at_s": start - t0,
        })

event.register("numba:compile", Listener())
from formcli.__main__ import main
sys.argv = ["formcli", *sys.argv[1:]]
code = 0
try:
    main()
except SystemExit as exc:
    code = exc.code or 0
json.dump({"records": records, "wall_s": time.perf_counter() - t0,
           "cpu_s": time.process_time() - c0, "code": code}, sys.stderr)
"""


def profile(scenario: str) -> dict:
    path = str((ROOT / scenario).resolve())
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, FORMCLI_AOT="0")  # (numba's JIT)
        done = subprocess.run(  # (not in ROOT: python -c would import its formcli/ folder)
            [sys.executable, "-c", CHILD, "run", path, "--out", f"{out}/run.mcap", "--force"],
            capture_output=True,
            text=True,
            env=env,
            cwd=out,
            check=False,
        )
    tail = done.stderr[done.stderr.rfind('{"records"') :]
    figures = json.loads(tail)
    figures["stdout"] = done.stdout
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="scenarios/paper.yaml")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args()
    figures = profile(args.scenario)
    records = figures["records"]
    print(f"formcli run {args.scenario}, empty numba cache (exit {figures['code']})")
    print(
        f"  {'kernel':<44} {'signature':<48} {'excl s':>7} {'incl s':>7} {'CPU excl':>8}"
        f" {'CPU incl':>8} {'at s':>6}"
    )
    for r in sorted(records, key=lambda r: r["at_s"]):
        name = "  " * r["depth"] + r["kernel"].removeprefix("formcli.")
        sig = r["signature"] if len(r["signature"]) <= 48 else r["signature"][:45] + "..."
        print(
            f"  {name:<44} {sig:<48} {r['exclusive_s']:>7.2f} {r['inclusive_s']:>7.2f}"
            f" {r['exclusive_cpu_s']:>8.2f} {r['inclusive_cpu_s']:>8.2f} {r['at_s']:>6.2f}"
        )
    compile_s = sum(r["exclusive_s"] for r in records)
    compile_cpu = sum(r["exclusive_cpu_s"] for r in records)
    first = min((r["at_s"] for r in records), default=float("nan"))
    print(
        f"  {len(records)} compiles, {compile_s:.2f} s in all ({compile_cpu:.2f} s CPU); process "
        f"{figures['wall_s']:.2f} s "
        f"wall, {figures['cpu_s']:.2f} s CPU; first compile at {first:.2f} s"
    )
    for line in figures["stdout"].splitlines():
        if "kernels" in line:
            print("  formcli says: " + line.strip())
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
