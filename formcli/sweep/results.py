"""``DIR/results.parquet``: one row per case, streamed to disk as cases finish.

Columns, in order: ``case``, one column per varied dotted path (named by the path), ``seed``,
then :data:`formcli.sweep.case.METRIC_COLUMNS`. A varied path's column is boolean, integer,
float or text when all its values are; values of other kinds (lists, mappings, mixed kinds)
are stored as JSON text.

Rows are buffered and written as Parquet row groups (:class:`ResultsWriter`), so that the
client holds at most a row group in memory whatever the number of cases. They go to
``DIR/.results.parquet.partial`` (created exclusively, never through a link, locked:
:class:`formcli.log_files.OutputFile`) and the file is renamed to ``results.parquet`` when
closed, which happens on every way out but a hard kill: a previous ``results.parquet`` is
never left half written. ``--resume`` copies the rows of the previous file first (batch by
batch), once it has checked that they are the sweep's cases, each once
(:func:`finished_cases`). A row that cannot be stored is reported by its case, never at the
cost of the other rows.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from formcli.errors import counted
from formcli.log.files import OutputFile
from formcli.sweep import RESULTS
from formcli.sweep.case import METRIC_COLUMNS
from formcli.sweep.spec import Sweep

METADATA_KEY = b"formcli.sweep"

_METRIC_TYPES = {
    "status": pa.string(),
    "message": pa.string(),
    "formation_reached": pa.bool_(),
    "max_abs_final_distance_error_m": pa.float64(),
    "max_abs_final_angle_error_deg": pa.float64(),
    "settle_time_s": pa.float64(),
    "max_abs_torque": pa.float64(),
    "solve_time_ms_median": pa.float64(),
    "solve_time_ms_p99": pa.float64(),
    "not_converged": pa.int64(),
    "wall_s": pa.float64(),
    "safe": pa.bool_(),
    "collisions": pa.int64(),
    "min_pair_distance_m": pa.float64(),
    "min_obstacle_clearance_m": pa.float64(),
    "limit_violations": pa.int64(),
}
assert tuple(_METRIC_TYPES) == METRIC_COLUMNS


class ResultsError(ValueError):
    """A results file that cannot be resumed; ``str()`` says why and what to do."""


def column_type(values: Iterable[Any]) -> pa.DataType:
    """The Arrow type of a varied path's column, from all its values (None: null)."""
    kinds = {type(v) for v in values if v is not None}
    if kinds and kinds <= {bool}:
        return pa.bool_()
    if kinds and kinds <= {int}:
        return pa.int64()
    if kinds and kinds <= {int, float}:
        return pa.float64()
    if kinds and kinds <= {str}:
        return pa.string()
    return pa.string() if kinds else pa.float64()


def encode(value: Any, kind: pa.DataType) -> Any:
    """``value`` as its column of type ``kind`` stores it."""
    if value is None:
        return None
    if kind == pa.float64():
        return float(value)
    if kind == pa.string() and not isinstance(value, str):
        return json.dumps(value)
    return value


def schema(sweep: Sweep) -> pa.Schema:
    """The results' schema for ``sweep``, with the sweep's fingerprint in its metadata."""
    fields = [pa.field("case", pa.int64(), nullable=False)]
    for path in sweep.varied:
        kind = column_type(sweep.column_value(c, path) for c in sweep.cases)
        fields.append(pa.field(path, kind))
    fields.append(pa.field("seed", pa.int64()))
    fields += [pa.field(name, kind) for name, kind in _METRIC_TYPES.items()]
    meta = {"digest": sweep.digest(), "cases": len(sweep.cases), "varied": sweep.varied}
    return pa.schema(fields, metadata={METADATA_KEY: json.dumps(meta).encode()})


def make_row(sweep: Sweep, case_index: int, outcome: dict[str, Any], kinds: pa.Schema) -> dict:
    """The results row of a case from its task's outcome (:func:`case.run_case`)."""
    case = sweep.cases[case_index]
    row: dict[str, Any] = {"case": case.index}
    for path in sweep.varied:
        row[path] = encode(sweep.column_value(case, path), kinds.field(path).type)
    row["seed"] = sweep.case_seed(case)
    for name in METRIC_COLUMNS:
        row[name] = outcome.get(name)
    return row


def finished_cases(directory: Path, sweep: Sweep) -> set[int]:
    """Cases with a row in ``DIR/results.parquet`` (empty when there is no file).

    Raises
    ------
    ResultsError
        The file is not readable Parquet, it holds another sweep's cases, or its rows are not
        the sweep's cases exactly once (a case the sweep does not have, a case twice: the
        message names them).
    """
    path = directory / RESULTS
    if not path.exists():
        return set()
    try:
        file = pq.ParquetFile(path)
    except Exception as exc:  # pyarrow raises several kinds for a damaged file
        raise ResultsError(
            f"{path} cannot be read as Parquet ({exc}); pass --force to run the sweep again"
        ) from None
    meta = json.loads((file.schema_arrow.metadata or {}).get(METADATA_KEY, b"{}"))
    if meta.get("digest") != sweep.digest():
        raise ResultsError(
            f"{path} holds the results of another sweep (its cases or base scenario differ from "
            f"{sweep.path}'s); --resume continues the same sweep only: pass --force to start "
            "again, or choose another --out"
        )
    missing = [name for name in schema(sweep).names if name not in file.schema_arrow.names]
    if missing:  # (an earlier formcli's results: the safety columns came later)
        raise ResultsError(
            f"{path} has no column {', '.join(missing)} (written by an earlier formcli); "
            "--resume cannot fill them in for its rows: pass --force to run the sweep again, "
            "or choose another --out"
        )
    try:
        cases = file.read(columns=["case"]).column("case").to_pylist()
    except Exception as exc:  # a damaged row group
        raise ResultsError(
            f"{path} cannot be read as Parquet ({exc}); pass --force to run the sweep again"
        ) from None
    known = range(len(sweep.cases))
    seen: dict[int, int] = {}
    for case in cases:
        seen[case] = seen.get(case, 0) + 1
    unknown = sorted(c for c in seen if c is None or c not in known)
    twice = sorted((c, n) for c, n in seen.items() if n > 1 and c in known)
    if unknown or twice:
        what = []
        if unknown:
            what.append(
                f"{counted(len(unknown), 'case')} the sweep does not have ({_listed(unknown)}; "
                f"its cases are 0 to {len(sweep.cases) - 1})"
            )
        if twice:
            listed = _listed([f"{c} ({n} rows)" for c, n in twice])
            what.append(f"{counted(len(twice), 'case')} more than once ({listed})")
        raise ResultsError(
            f"{path} holds {' and '.join(what)}: a sweep's results hold each case once; nothing "
            "was changed: pass --force to run the sweep again, or choose another --out"
        )
    return set(seen)


def _listed(items: list, most: int = 10) -> str:
    """``items`` for a message, the first ``most`` of them."""
    shown = ", ".join(str(i) for i in items[:most])
    return shown + (f" and {len(items) - most} more" if len(items) > most else "")


class ResultsWriter:
    """Streams rows to ``DIR/results.parquet`` (see the module's docstring).

    Parameters
    ----------
    directory : Path
    schema : pyarrow.Schema
    keep_previous : bool
        Copy the rows of an existing ``results.parquet`` first (``--resume``); it is then
        replaced when the writer closes.
    rows_per_group : int
        Rows buffered before a row group is written (also written every ``seconds``).

    Raises
    ------
    formcli.log_files.OutputPathError
        The results file or its partial file cannot be written (a link, another sweep
        writing it, a partial file left without ``keep_previous``).
    """

    def __init__(
        self,
        directory: Path,
        schema: pa.Schema,
        keep_previous: bool = False,
        rows_per_group: int = 256,
        seconds: float = 10.0,
    ) -> None:
        self.path = directory / RESULTS
        self.schema = schema
        self.rows_per_group = rows_per_group
        self.seconds = seconds
        self._rows: list[dict] = []
        self._last = time.monotonic()
        self.written = 0
        self.lost: list[tuple[int, str]] = []
        """Cases whose row could not be stored, with why (:meth:`close` raises on them)."""
        self._output = OutputFile(self.path, keep_previous, "--out", "results file")
        self.partial = self._output.partial
        try:
            self._writer = pq.ParquetWriter(self._output.file, schema)
            if keep_previous and self.path.exists():
                for batch in pq.ParquetFile(self.path).iter_batches(batch_size=rows_per_group):
                    table = pa.Table.from_batches([batch]).cast(schema)
                    self._writer.write_table(table)
                    self.written += table.num_rows
        except BaseException:
            self._output.discard()
            raise

    def add(self, row: dict) -> None:
        """Buffer one row; write a row group when the buffer is full or old."""
        self._rows.append(row)
        if len(self._rows) >= self.rows_per_group or time.monotonic() - self._last > self.seconds:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows; a row that cannot be stored (a value its column's type
        does not hold) is left out and counted in :attr:`lost`, the others are written."""
        rows, self._rows = self._rows, []
        self._last = time.monotonic()
        if not rows:
            return
        try:
            table = pa.Table.from_pylist(rows, schema=self.schema)
        except (pa.ArrowException, OverflowError, TypeError, ValueError):
            kept = []
            for row in rows:  # which rows: each one alone
                try:
                    pa.Table.from_pylist([row], schema=self.schema)
                except (pa.ArrowException, OverflowError, TypeError, ValueError) as exc:
                    self.lost.append((int(row["case"]), f"{type(exc).__name__}: {exc}"))
                else:
                    kept.append(row)
            if not kept:
                return
            table = pa.Table.from_pylist(kept, schema=self.schema)
        self._writer.write_table(table)
        self.written += table.num_rows

    def close(self) -> Path:
        """Write what is buffered, close the file and put it in place; returns its path.

        Raises
        ------
        ResultsError
            Some rows could not be stored (after the others were published); names them.
        """
        try:
            self.flush()
            self._writer.close()
        except BaseException:
            self._output.discard()  # (the previous results.parquet is left as it was)
            raise
        self._output.publish()
        if self.lost:
            cases = _listed([case for case, _ in self.lost])
            raise ResultsError(
                f"{counted(len(self.lost), 'row')} could not be stored in {self.path} (cases "
                f"{cases}: {self.lost[0][1]}); the other rows are there, `--resume` runs "
                "these cases again"
            )
        return self.path


def read_results(directory: Path) -> pa.Table:
    """``DIR/results.parquet`` as an Arrow table, sorted by case."""
    table = pq.read_table(directory / RESULTS)
    return table.sort_by("case")
