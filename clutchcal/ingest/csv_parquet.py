"""CSV and Parquet logs with any column names (read with pyarrow).

Every numeric (or boolean) column becomes a row-aligned source named as the column;
the time column is ``time`` or the one the channel map names for ``[signals.time]``.
Text columns are left out (listed in ``meta["dropped_columns"]``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from clutchcal.errors import LogFormatError
from clutchcal.ingest.sources import Series, Sources


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _first_line(e: Exception) -> str:
    s = str(e).strip()
    return s.splitlines()[0] if s else type(e).__name__


def _read_arrow(p: Path, fmt: str) -> pa.Table:
    try:
        if fmt == "csv":
            return pacsv.read_csv(p, convert_options=pacsv.ConvertOptions(
                strings_can_be_null=True))
        return pq.read_table(p)
    except (pa.ArrowException, OSError, ValueError, TypeError, IndexError) as e:
        raise LogFormatError(f"cannot read {fmt.upper()}: {_first_line(e)}",
                             path=p) from None


def table_sources(table: pa.Table, *, path: str, fmt: str, sha256: str = "") -> Sources:
    """Row-aligned sources from an Arrow table (numeric and boolean columns)."""
    if table.num_columns == 0:
        raise LogFormatError("log is empty (no columns)", path=path)
    if table.num_rows == 0:
        raise LogFormatError("log is empty (no rows)", path=path)
    series, dropped = {}, []
    for name, col in zip(table.column_names, table.columns):
        typ = col.type
        if pa.types.is_boolean(typ):
            col = pc.cast(col, pa.float64())
        elif pa.types.is_integer(typ) or pa.types.is_floating(typ) \
                or pa.types.is_decimal(typ):
            col = pc.cast(col, pa.float64()) if not pa.types.is_float64(typ) else col
        elif pa.types.is_null(typ):
            col = pa.chunked_array([pa.nulls(len(col), pa.float64())])
        else:
            dropped.append(str(name))
            continue
        values = col.to_numpy()  # nulls become nan for float64
        series[str(name)] = Series(np.asarray(values, dtype=np.float64),
                                   flag=pa.types.is_boolean(typ))
    if not series:
        raise LogFormatError("no numeric columns", path=path)
    meta = {"format": fmt, "sha256": sha256, "rows": table.num_rows}
    if dropped:
        meta["dropped_columns"] = dropped
    return Sources(series, path, meta)


def read_table_sources(path: str | Path) -> Sources:
    """Read a CSV or Parquet file (by extension) as row-aligned sources."""
    from concurrent.futures import ThreadPoolExecutor

    p = Path(path)
    fmt = "csv" if p.suffix.lower() in (".csv", ".txt", ".tsv") else "parquet"
    with ThreadPoolExecutor(1) as pool:  # hashlib and Arrow both release the GIL
        digest = pool.submit(file_sha256, p)
        table = _read_arrow(p, fmt)
        sha = digest.result()
    try:
        return table_sources(table, path=str(p), fmt=fmt, sha256=sha)
    except UnicodeDecodeError:
        raise LogFormatError("column names are not UTF-8 text", path=p) from None
