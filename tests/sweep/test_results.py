"""formcli.sweep.results: a row that cannot be stored never costs the rows already computed."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from formcli.sweep import RESULTS
from formcli.sweep.results import ResultsError, ResultsWriter


def test_a_row_that_cannot_be_stored_costs_only_itself(tmp_path):
    """Issue 25: one value beyond its column's type (an int64 overflow) raised in
    ``flush`` and every row of the sweep was lost. Now the other rows are published and
    the error names the case that could not be stored."""
    schema = pa.schema([pa.field("case", pa.int64(), nullable=False), ("seed", pa.int64())])
    writer = ResultsWriter(tmp_path, schema, rows_per_group=10)
    for case in range(4):
        writer.add({"case": case, "seed": 2**70 if case == 2 else case})
    with pytest.raises(ResultsError, match=r"1 row could not be stored .*cases 2"):
        writer.close()
    rows = pq.read_table(tmp_path / RESULTS).to_pylist()
    assert rows == [{"case": c, "seed": c} for c in (0, 1, 3)]
    assert sorted(p.name for p in tmp_path.iterdir()) == [RESULTS]
