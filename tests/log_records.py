"""Synthetic run records for the log writer and reader tests (no controller involved)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from formcli.log.reader import RobotLog, iter_steps, read_log
from formcli.records import RobotInfo, RobotStep, RunInfo, SolveRecord, StepRecord

#: Keys of each robot in ``formcli inspect --json`` (a public interface).
INSPECT_ROBOT_KEYS = {
    "role",
    "leader",
    "tau_r",
    "tau_l",
    "speed",
    "omega",
    "final_distance_error_m",
    "final_angle_error_deg",
}

DT = 0.05
NAN = float("nan")


def make_info(steps: int = 12, scenario_text: str = "name: chain\ndt: 0.05\n") -> RunInfo:
    """Three robots in a chain: leader <- follower1 <- follower2.

    The default scenario text is not a valid scenario (the scene then has no reference path
    and there are no torque-limit events); pass a real scenario's text to have them.
    """
    robots = (
        RobotInfo("leader", "leader", None, 10.0, 0.05, 0.15, 0.20),
        RobotInfo("follower1", "follower", "leader", 9.5, 0.05, 0.15, 0.19),
        RobotInfo("follower2", "follower", "follower1", 9.0, 0.06, 0.16, 0.18),
    )
    return RunInfo(
        scenario_name="chain",
        scenario_text=scenario_text,
        scenario_path="scenarios/chain.yaml",
        solver="sdnn",
        solver_options={"max_iter": 200, "tol": 1e-6, "warm_start": True},
        dt=DT,
        steps=steps,
        robots=robots,
        versions={"formcli": "0.1.0", "numpy": np.__version__},
    )


def make_step(k: int, info: RunInfo, solve_time: float | None = None) -> StepRecord:
    """Synthetic step k; solve time varies unless ``solve_time`` is given (s)."""
    robots = []
    for i, r in enumerate(info.robots):
        root = r.leader is None
        robots.append(
            RobotStep(
                name=r.name,
                state=np.array(
                    [i + 0.1 * k, -0.5 * i + 0.01 * k, 0.2 * k - i, 0.5 + 0.01 * k, -0.1 * i]
                ),
                torque=np.array([0.3 * math.sin(k + i), -0.2 * math.cos(k)]),
                reference=np.array([i + 0.1 * k + 0.05, -0.5 * i, 0.2 * k]),
                distance=NAN if root else 1.0 + 0.5 / (k + 1),
                desired_distance=NAN if root else 1.0,
                angle=NAN if root else 3.1,
                desired_angle=NAN if root else -3.1 + 0.001 * k,
                solve=SolveRecord(
                    status="solved" if k % 5 else "max_iter",
                    converged=k % 5 != 0,
                    iterations=5 + (k + i) % 4,
                    residual=1e-7 * (k + 1),
                    solve_time=1e-3 * (1 + (3 * k + i) % 5) if solve_time is None else solve_time,
                ),
            )
        )
    return StepRecord(index=k, time=k * DT, robots=tuple(robots))


@dataclass(frozen=True)
class Decoded:
    """One message of a log, decoded with the schema stored in the file."""

    topic: str
    schema: str
    log_time: int
    publish_time: int
    sequence: int
    message: Any


def decode_all(path: Path) -> list[Decoded]:
    """Every message of an MCAP file, in file order, decoded from the file's own schemas.

    Uses the ``mcap`` reader and ``mcap_protobuf``'s decoder, which builds the message classes
    from the ``FileDescriptorSet`` stored in each schema record (never the writer's classes);
    fails when a message has no decoder.
    """
    out = []
    with Path(path).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert schema is not None, f"{channel.topic} has no schema"
            out.append(
                Decoded(
                    channel.topic,
                    schema.name,
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    decoded,
                )
            )
    return out


def assert_steps_are_the_arrays(path: Path) -> int:
    """``iter_steps`` of ``path`` gives the steps of ``read_log``, every field the same."""
    log = read_log(path)
    names = tuple(r.name for r in log.info.robots)
    count = 0
    for k, step in enumerate(iter_steps(path)):
        assert step.names == names
        first = log.robots[names[0]]
        assert (step.step, step.time) == (int(first.step[k]), float(first.time[k]))
        for f in fields(RobotLog):
            if f.name in ("info", "step", "time"):
                continue
            by_robot = [getattr(log.robots[n], f.name)[k] for n in names]
            got = getattr(step, f.name)
            if isinstance(got, list):
                assert got == by_robot, f.name
            else:
                np.testing.assert_array_equal(got, np.array(by_robot), err_msg=f.name)
        count += 1
    assert count == log.steps
    return count
