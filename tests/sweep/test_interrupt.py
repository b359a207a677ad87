"""Ctrl-C during `formcli sweep`: the finished rows are kept and --resume runs the rest."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import yaml
from cli_helpers import invoke
from paths import PAPER

from formcli.sweep import RESULTS

START_TIMEOUT_S = 60.0
CASES = 120


def test_ctrl_c_keeps_the_finished_rows(tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C: exit 130, the finished
    rows in results.parquet, and --resume runs the rest."""
    grid = {
        "mpc.horizon": [15, 20, 25, 30, 35],
        "robots.follower1.initial_state.x": [-0.9, -0.8, -0.7, -0.6, -0.5, -0.4],
        "robots.follower2.initial_state.x": [-0.6, -0.5, -0.4, -0.3],
    }
    # 120 cases of the whole paper run: several seconds on one worker, so that the signal
    # 1.5 s after the start comes while cases still run (30 once finished before it)
    sweep_file = tmp_path / "sweep.yaml"
    sweep_file.write_text(yaml.safe_dump({"scenario": str(PAPER), "grid": grid}))
    out = tmp_path / "out"
    formcli = [sys.executable, "-m", "formcli.cli.main"]
    process = subprocess.Popen(
        [*formcli, "sweep", str(sweep_file), "--out", str(out), "--workers", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        text=True,
    )
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (out / "sweep.yaml").exists():  # written once the cluster is up
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the sweep did not start in time"
            time.sleep(0.05)
        time.sleep(1.5)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    assert process.returncode == 130, err
    assert "--resume` runs the rest" in err and "Traceback" not in err
    rows = pq.read_table(out / RESULTS).to_pylist()
    assert len(rows) < CASES
    assert all(r["status"] == "completed" for r in rows)  # no case lost to the signal is a row
    resumed = invoke("sweep", sweep_file, "--out", out, "--workers", "1", "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert sorted(pq.read_table(out / RESULTS).column("case").to_pylist()) == list(range(CASES))
