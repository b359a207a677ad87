"""``DIR/results.parquet``: one row per case, streamed to disk as cases finish.

Columns, in order: ``case``, one column per varied dotted path (named by the path), ``seed``,
then :data:`formcli.sweep.case.METRIC_COLUMNS`. A varied path's column is boolean, integer,
float or text when all its values are; values of other kinds (lists, mappings, mixed kinds)
are stored as JSON text.

Rows are buffered and written as Parquet row groups (:class:`ResultsWriter`), so that the
client holds at most a row group in memory whatever the number of cases. They go to
``DIR/.results.parquet.partial`` and the file is renamed to ``results.parquet`` when closed,
which happens on every way out but a hard kill: a previous ``results.parquet`` is never
left half written. ``--resume`` copies the rows of the previous file first (batch by batch).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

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
        The file is not readable Parquet, or it holds another sweep's cases.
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
    return set(file.read(columns=["case"]).column("case").to_pylist())


class ResultsWriter:
    """Streams rows to ``DIR/results.parquet`` (see the module's docstring).

    Parameters
    ----------
    directory : Path
    schema : pyarrow.Schema
    keep_previous : bool
        Copy the rows of an existing ``results.parquet`` first (``--resume``).
    rows_per_group : int
        Rows buffered before a row group is written (also written every ``seconds``).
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
        self.partial = directory / f".{RESULTS}.partial"
        self.schema = schema
        self.rows_per_group = rows_per_group
        self.seconds = seconds
        self._rows: list[dict] = []
        self._last = time.monotonic()
        self.written = 0
        self._writer = pq.ParquetWriter(self.partial, schema)
        if keep_previous and self.path.exists():
            for batch in pq.ParquetFile(self.path).iter_batches(batch_size=rows_per_group):
                table = pa.Table.from_batches([batch]).cast(schema)
                self._writer.write_table(table)
                self.written += table.num_rows

    def add(self, row: dict) -> None:
        """Buffer one row; write a row group when the buffer is full or old."""
        self._rows.append(row)
        if len(self._rows) >= self.rows_per_group or time.monotonic() - self._last > self.seconds:
            self.flush()

    def flush(self) -> None:
        if self._rows:
            self._writer.write_table(pa.Table.from_pylist(self._rows, schema=self.schema))
            self.written += len(self._rows)
            self._rows.clear()
        self._last = time.monotonic()

    def close(self) -> Path:
        """Write what is buffered, close the file and put it in place; returns its path."""
        self.flush()
        self._writer.close()
        os.replace(self.partial, self.path)
        return self.path


def read_results(directory: Path) -> pa.Table:
    """``DIR/results.parquet`` as an Arrow table, sorted by case."""
    table = pq.read_table(directory / RESULTS)
    return table.sort_by("case")
