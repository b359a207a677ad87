"""Golden logs: re-run shipped scenarios and compare their logs with the stored ones.

``tests/golden/`` holds one short log per :data:`CASES` entry, made by ``formcli run``. The
golden test re-runs each case the same way and calls :func:`compare_logs`, which checks, in
this order, and stops at the first difference:

1. the channels: the same topics with the same schema names and encodings;
2. per topic, the same number of messages with the same log times (exactly), each taken
   relative to its log's epoch (``log_epoch_ns`` of ``formcli.run``; 0 in logs written
   before it existed), so a golden written at one epoch checks a run at another;
3. every message, in file order, decoded with the schemas stored in each file: every field
   equal (timestamps exactly, after each log's epoch), floating-point fields within
   ``|a - b| <= abs_tol + rel_tol * max(|a|, |b|)`` (NaN equals NaN), every other field
   (integers such as ``iterations``, strings, booleans, enums, repeated-field lengths)
   exactly; wall-clock fields (``SolverStep.solve_time_ms``) are skipped;
4. the ``formcli.run`` metadata (but for ``scenario_path`` and ``log_epoch_ns``) and
   ``formcli.result``; the package versions are not compared. A value that is a JSON
   document (the result's ``extra``, with the formation verdict's error maxima) is compared
   as one: its floats within the tolerance below, the rest exactly.

Golden runs use the fixed epoch :data:`GOLDEN_EPOCH` (``FORMCLI_EPOCH``), so a regenerated
golden is deterministic and still shows a real date in Foxglove.

Tolerance: ``abs_tol = 1e-9``, ``rel_tol = 1e-7``. On one machine a run is bit-for-bit
repeatable (but for the solve times), so any tolerance only has to absorb floating-point
reordering between builds of numpy, BLAS or numba, which changes results near 1e-15 relative
and, through 60 closed-loop steps of a stable formation, stays far below 1e-9. The signals are
of order 0.01-10 (m, N·m, rad/s), and a real change moves them much more: a 5 % mass change
moves the first torque by about 1e-3 N·m. The solvers' own tolerances (SDN 1e-9, OSQP 1e-8)
bound how much a changed but still correct solve may move the answer, so a larger
difference in a golden run means the computation changed. Iteration counts are compared
exactly: they are deterministic for a given machine and library versions (the SDN's warm start
passes its equilibrium test at once on this scenario; OSQP checks termination every 25
iterations); a different BLAS or CPU could in principle move an OSQP count across a check, and
then the goldens are regenerated on purpose.

Regenerate the goldens (from the repository root)::

    python -m formcli.golden regenerate

and check them without pytest with ``python -m formcli.golden check``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from formcli.errors import counted
from formcli.log.epoch import EPOCH_ENV
from formcli.log.topics import LOG_EPOCH_KEY, RESULT_METADATA, RUN_METADATA, log_epoch_ns

ROOT = Path(__file__).resolve().parents[1]
"""The source tree this module is in (holds ``scenarios/`` and ``tests/golden/``)."""

GOLDEN_DIR = ROOT / "tests" / "golden"

_TIMESTAMP = "google.protobuf.Timestamp"

GOLDEN_EPOCH = "2026-01-01T00:00:00Z"
"""``FORMCLI_EPOCH`` of the golden runs: a fixed date keeps their log times deterministic."""


@dataclass(frozen=True)
class GoldenCase:
    """One golden log: a shipped scenario, a solver and a number of steps.

    Attributes
    ----------
    name : str
        File stem of the golden log (``tests/golden/<name>.mcap``).
    scenario : str
        Scenario path relative to the repository root.
    solver : str
        Solver name passed as ``--solver``.
    steps : int
        Control steps (``--steps``).
    """

    name: str
    scenario: str
    solver: str
    steps: int

    def scenario_path(self, root: Path = ROOT) -> Path:
        """The scenario file under ``root``."""
        return root / self.scenario

    def golden_path(self, directory: Path = GOLDEN_DIR) -> Path:
        """The stored golden log."""
        return directory / f"{self.name}.mcap"


CASES: tuple[GoldenCase, ...] = (
    GoldenCase("paper-sdn", "scenarios/paper.yaml", "sdn", 60),
    GoldenCase("paper-osqp", "scenarios/paper.yaml", "osqp", 60),
)
"""The golden logs (60 steps = 3 s of the paper's run: the start transient and the straight)."""


@dataclass(frozen=True)
class Tolerance:
    """How closely two logs must agree.

    Attributes
    ----------
    abs_tol, rel_tol : float
        Floating-point fields agree when ``|a - b| <= abs_tol + rel_tol * max(|a|, |b|)``.
    skip : frozenset of (str, str)
        ``(schema name, top-level field)`` pairs not compared (wall-clock fields).
    """

    abs_tol: float = 1e-9
    rel_tol: float = 1e-7
    skip: frozenset[tuple[str, str]] = field(
        default_factory=lambda: frozenset({("formcli.SolverStep", "solve_time_ms")})
    )

    def close(self, a: float, b: float) -> bool:
        """Whether two floats agree (NaN agrees with NaN, an infinity with itself)."""
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        if math.isinf(a) or math.isinf(b):
            return a == b
        return abs(a - b) <= self.abs_tol + self.rel_tol * max(abs(a), abs(b))

    def bound(self, a: float, b: float) -> float:
        """The allowed difference between ``a`` and ``b``."""
        return self.abs_tol + self.rel_tol * max(abs(a), abs(b))


DEFAULT_TOLERANCE = Tolerance()


@dataclass(frozen=True)
class Difference:
    """The first place where two logs differ.

    Attributes
    ----------
    topic : str
        Topic (or ``metadata <name>`` / ``channels``).
    step : int or None
        Control step of the message (log time / dt), None outside messages.
    log_time : int or None
        Log time of the message (ns) after its log's epoch: the scenario time.
    field : str
        Field path in the message, e.g. ``tau_r`` or ``entities[3].lines[0].points[7].x``.
    golden, actual : object
        The two values.
    note : str
        Why they differ (tolerance exceeded, lengths differ, ...).
    differing_messages : int
        Messages of the topic and count that differ in all (0 when not counted).
    """

    topic: str
    step: int | None
    log_time: int | None
    field: str
    golden: Any
    actual: Any
    note: str = ""
    differing_messages: int = 0

    def __str__(self) -> str:
        where = f"topic {self.topic}"
        if self.step is not None:
            seconds = "" if self.log_time is None else f" (t = {self.log_time / 1e9:.3f} s)"
            where += f", step {self.step}{seconds}"
        text = (
            f"{where}, field {self.field}: golden {_show(self.golden)} != "
            f"actual {_show(self.actual)}"
        )
        if self.note:
            text += f" ({self.note})"
        if self.differing_messages:
            differ = "differs" if self.differing_messages == 1 else "differ"
            text += f"; {counted(self.differing_messages, 'message')} {differ} in all"
        return text


def _show(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return str(value)


@dataclass
class _Log:
    topics: dict[str, tuple[str, str]]  # topic -> (schema name, message encoding)
    messages: list[tuple[str, int, Any]]  # (topic, log time, decoded) in file order
    metadata: dict[str, dict[str, str]]


def _read(path: Path) -> _Log:
    with Path(path).open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            raise ValueError(f"{path}: no MCAP summary (an unfinished log?)")
        topics = {
            c.topic: (summary.schemas[c.schema_id].name, c.message_encoding)
            for c in summary.channels.values()
        }
        messages = [
            (channel.topic, message.log_time, decoded)
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False)
        ]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return _Log(topics=topics, messages=messages, metadata=metadata)


def _fields(golden: Any, actual: Any) -> Iterator[tuple[str, Any, Any, Any]]:
    """``(name, descriptor, golden value, actual value)`` over both messages' fields."""
    g_fields = {f.name: f for f in golden.DESCRIPTOR.fields}
    a_fields = {f.name: f for f in actual.DESCRIPTOR.fields}
    for name in list(g_fields) + [n for n in a_fields if n not in g_fields]:
        descriptor = g_fields.get(name) or a_fields[name]
        g = getattr(golden, name) if name in g_fields else _default(descriptor)
        a = getattr(actual, name) if name in a_fields else _default(descriptor)
        yield name, descriptor, g, a


def _default(descriptor: Any) -> Any:
    if _is_repeated(descriptor):
        return []
    if descriptor.message_type is not None:
        return None
    return descriptor.default_value


def _is_repeated(descriptor: Any) -> bool:
    repeated = getattr(descriptor, "is_repeated", None)
    if repeated is not None:
        return bool(repeated)
    return descriptor.label == descriptor.LABEL_REPEATED


def _diff_message(
    golden: Any,
    actual: Any,
    tol: Tolerance,
    prefix: str = "",
    skip: frozenset[str] = frozenset(),
    epochs: tuple[int, int] = (0, 0),
) -> tuple[str, Any, Any, str] | None:
    """First differing field of two decoded messages: ``(path, golden, actual, note)``.

    Timestamps (``google.protobuf.Timestamp``) are compared exactly, each after its log's
    epoch (``epochs``: golden, actual; ns).
    """
    for name, descriptor, g, a in _fields(golden, actual):
        if name in skip:
            continue
        path = f"{prefix}{name}"
        if _is_repeated(descriptor):
            g, a = list(g), list(a)
            if len(g) != len(a):
                return f"{path}.length", len(g), len(a), "lengths differ"
            for i, (gi, ai) in enumerate(zip(g, a, strict=True)):
                found = _diff_value(descriptor, gi, ai, tol, f"{path}[{i}]", epochs)
                if found:
                    return found
        else:
            found = _diff_value(descriptor, g, a, tol, path, epochs)
            if found:
                return found
    return None


def _diff_value(
    descriptor: Any, g: Any, a: Any, tol: Tolerance, path: str, epochs: tuple[int, int]
) -> tuple[str, Any, Any, str] | None:
    if descriptor.message_type is not None:
        if g is None or a is None:
            return None if g is a else (path, g, a, "present in one log only")
        if descriptor.message_type.full_name == _TIMESTAMP:
            gt = g.seconds * 1_000_000_000 + g.nanos - epochs[0]
            at = a.seconds * 1_000_000_000 + a.nanos - epochs[1]
            return None if gt == at else (path, gt, at, "times after the epochs differ (ns)")
        return _diff_message(g, a, tol, prefix=f"{path}.", epochs=epochs)
    if isinstance(g, float) or isinstance(a, float):
        if not tol.close(float(g), float(a)):
            bound = tol.bound(float(g), float(a))
            return path, float(g), float(a), f"|diff| {abs(g - a):.3g} > tolerance {bound:.3g}"
        return None
    if g != a:
        return path, g, a, "not equal"
    return None


def compare_logs(
    golden: str | Path, actual: str | Path, tolerance: Tolerance = DEFAULT_TOLERANCE
) -> Difference | None:
    """Compare a log with its golden; the first difference, or None when they agree.

    Parameters
    ----------
    golden, actual : str or Path
        Finished MCAP logs written by ``formcli run``.
    tolerance : Tolerance
        See the module docstring.

    Returns
    -------
    Difference or None
    """
    g, a = _read(Path(golden)), _read(Path(actual))
    for topic in sorted(set(g.topics) | set(a.topics)):
        if g.topics.get(topic) != a.topics.get(topic):
            return Difference(
                topic, None, None, "schema", g.topics.get(topic), a.topics.get(topic), "channel"
            )
    dt_ns = _dt_ns(g.metadata)
    g_epoch = log_epoch_ns(g.metadata.get(RUN_METADATA, {}))
    a_epoch = log_epoch_ns(a.metadata.get(RUN_METADATA, {}))

    def step_of(log_time: int) -> int | None:
        return None if dt_ns is None else int(round(log_time / dt_ns))

    g_by_topic: dict[str, list[tuple[int, Any]]] = {}
    a_by_topic: dict[str, list[tuple[int, Any]]] = {}
    for topic, log_time, decoded in g.messages:
        g_by_topic.setdefault(topic, []).append((log_time - g_epoch, decoded))
    for topic, log_time, decoded in a.messages:
        a_by_topic.setdefault(topic, []).append((log_time - a_epoch, decoded))
    for topic in sorted(g.topics):
        gm, am = g_by_topic.get(topic, []), a_by_topic.get(topic, [])
        if len(gm) != len(am):
            return Difference(topic, None, None, "message count", len(gm), len(am), "counts")
        for (gt, _), (at, _) in zip(gm, am, strict=True):
            if gt != at:
                return Difference(topic, step_of(gt), gt, "log_time", gt, at, "log times")
    first: Difference | None = None
    counted: dict[str, int] = {}
    index: dict[str, int] = {}
    for topic, log_time, decoded in g.messages:
        i = index.get(topic, 0)
        index[topic] = i + 1
        other = a_by_topic[topic][i][1]
        schema = g.topics[topic][0]
        skip = frozenset(f for s, f in tolerance.skip if s == schema)
        found = _diff_message(decoded, other, tolerance, skip=skip, epochs=(g_epoch, a_epoch))
        if found is None:
            continue
        counted[topic] = counted.get(topic, 0) + 1
        if first is None:
            path, gv, av, note = found
            t = log_time - g_epoch
            first = Difference(topic, step_of(t), t, path, gv, av, note)
    if first is not None:
        return replace(first, differing_messages=sum(counted.values()))
    for name, ignore in (
        (RUN_METADATA, {"scenario_path", LOG_EPOCH_KEY}),
        (RESULT_METADATA, set()),
    ):
        gm_, am_ = g.metadata.get(name, {}), a.metadata.get(name, {})
        for key in sorted(set(gm_) | set(am_)):
            gv, av = gm_.get(key), am_.get(key)
            if key not in ignore and gv != av and not _same_json(gv, av, tolerance):
                return Difference(f"metadata {name}", None, None, key, gv, av)
    return None


def _same_json(golden: str | None, actual: str | None, tolerance: Tolerance) -> bool:
    """Whether two metadata values are the same JSON document, its floats within
    ``tolerance`` like the messages' (the result's formation verdict holds maxima of the run's
    errors, which move in the last digits between CPUs); everything else exactly."""
    try:
        g, a = json.loads(golden or ""), json.loads(actual or "")
    except ValueError:
        return False
    return _same_value(g, a, tolerance)


def _same_value(g: Any, a: Any, tolerance: Tolerance) -> bool:
    if isinstance(g, dict) and isinstance(a, dict):
        return g.keys() == a.keys() and all(_same_value(g[k], a[k], tolerance) for k in g)
    if isinstance(g, list) and isinstance(a, list):
        return len(g) == len(a) and all(
            _same_value(x, y, tolerance) for x, y in zip(g, a, strict=True)
        )
    if isinstance(g, float) and isinstance(a, float):
        return tolerance.close(g, a)
    return type(g) is type(a) and g == a


def _dt_ns(metadata: dict[str, dict[str, str]]) -> float | None:
    try:
        return float(metadata[RUN_METADATA]["dt"]) * 1e9
    except (KeyError, ValueError):
        return None


def run_case(case: GoldenCase, out: Path, scenario: Path | None = None) -> Path:
    """Run a golden case with ``formcli run`` and write its log to ``out``.

    Parameters
    ----------
    case : GoldenCase
    out : Path
        Log to write (overwritten).
    scenario : Path, optional
        Another scenario file to run instead of the case's (to test the comparison).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    RuntimeError
        ``formcli run`` failed; the message holds its output.
    """
    from typer.testing import CliRunner

    from formcli.cli.main import app

    path = case.scenario_path() if scenario is None else scenario
    args = ["run", str(path), "--solver", case.solver, "--steps", str(case.steps)]
    args += ["--out", str(out), "--force"]
    result = CliRunner().invoke(app, args, env={EPOCH_ENV: GOLDEN_EPOCH})
    if result.exit_code != 0:
        raise RuntimeError(
            f"formcli {' '.join(args)} failed ({result.exit_code}):\n{result.output}"
        )
    return out


def regenerate(directory: Path = GOLDEN_DIR, cases: Sequence[GoldenCase] = CASES) -> list[Path]:
    """Write every golden log again (on purpose: after a change that alters the numbers)."""
    directory.mkdir(parents=True, exist_ok=True)
    return [run_case(case, case.golden_path(directory)) for case in cases]


def check(directory: Path, scratch: Path, cases: Sequence[GoldenCase] = CASES) -> int:
    """Re-run every case into ``scratch`` and compare; print the result, return a shell code."""
    failed = 0
    for case in cases:
        actual = run_case(case, scratch / f"{case.name}.mcap")
        difference = compare_logs(case.golden_path(directory), actual)
        if difference is None:
            print(f"{case.name}: matches {case.golden_path(directory)}")
        else:
            failed += 1
            print(f"{case.name}: differs from {case.golden_path(directory)}: {difference}")
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m formcli.golden {regenerate,check} [--dir DIR]``."""
    parser = argparse.ArgumentParser(
        prog="python -m formcli.golden", description=(__doc__ or "").splitlines()[0]
    )
    parser.add_argument("command", choices=("regenerate", "check"))
    parser.add_argument("--dir", type=Path, default=GOLDEN_DIR, help="golden log directory")
    args = parser.parse_args(argv)
    if args.command == "regenerate":
        for path in regenerate(args.dir):
            print(f"wrote {path}")
        return 0
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        return check(args.dir, Path(scratch))


if __name__ == "__main__":
    sys.exit(main())
