"""The MCAP writer's ``FastWriter.add_messages`` on a per-robot log's step: CPU µs per
message, the best of 5 rounds (issue 22: the per-robot log writes two messages a robot-step).

    python benchmarks/bench_mcap_writer.py
    PYTHONPATH=/path/to/older/tree python benchmarks/bench_mcap_writer.py   # the older code

Each round writes ``--steps`` steps of ``--robots`` x 2 messages (120 and 180 bytes, each
robot's two channels, the formcli log's chunk size and zstd) to memory; timed is
``add_messages`` with the chunks it ends (their compression included), not ``finish``.
"""

from __future__ import annotations

import argparse
import io
import time

from mcap.writer import CompressionType

from formcli.log.mcap import FastWriter


def one_round(robots: int, steps: int) -> float:
    """CPU seconds of ``add_messages`` over the steps."""
    writer = FastWriter(io.BytesIO(), chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
    writer.start(profile="", library="bench")
    schema = writer.register_schema(name="s", encoding="protobuf", data=b"\x01")
    ids = writer.register_channels(
        [(f"/robots/r{i}/{t}", "protobuf", schema) for i in range(robots) for t in ("a", "b")]
    )
    payload = {0: bytes(range(120)), 1: bytes(range(180))}
    used = 0.0
    for step in range(steps):
        messages = [(c, step, payload[k % 2]) for k, c in enumerate(ids)]
        begin = time.process_time()
        writer.add_messages(messages, 1_000_000 * step)
        used += time.process_time() - begin
    writer.finish()
    return used


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()
    best = min(one_round(args.robots, args.steps) for _ in range(5))
    per_message = best / (args.robots * 2 * args.steps) * 1e6
    print(f"{args.robots} robots, {args.steps} steps: {per_message:.3f} us a message")


if __name__ == "__main__":
    main()
