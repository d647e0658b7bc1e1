"""Canonical CSV and Parquet: a ``time`` column and one column per canonical signal.

CSV is read with pyarrow's multithreaded reader and written with a fixed float format
(``%.9g``), so the same log gives byte-identical files.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from clutchcal.errors import LogFormatError, first_line
from clutchcal.outputs import write_atomic
from clutchcal.signals import Log


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _table_to_frame(table: pa.Table, path: Path) -> pd.DataFrame:
    if table.num_rows == 0:
        raise LogFormatError("log is empty (no rows)", path=path)
    return table.to_pandas()


def read_table(path: str | Path) -> pd.DataFrame:
    """Read a CSV or Parquet file as a frame with the file's own column names."""
    p = Path(path)
    try:
        if p.suffix.lower() == ".csv":
            table = pacsv.read_csv(p)
        else:
            table = pq.read_table(p)
    except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as e:
        raise LogFormatError(f"cannot read: {first_line(e)}", path=p) from None
    return _table_to_frame(table, p)


def read_canonical(path: str | Path) -> Log:
    """Read a canonical CSV or Parquet log (columns named as in ``SIGNALS``)."""
    p = Path(path)
    df = read_table(p)
    log = Log.from_dataframe(df, source=str(p),
                             meta={"format": p.suffix.lower().lstrip("."),
                                   "sha256": file_sha256(p)})
    return log


def write_canonical(log: Log, path: str | Path, *, force: bool = False) -> Path:
    """Write ``log`` as canonical CSV or Parquet, chosen by the extension."""
    p = Path(path)
    suffix = p.suffix.lower()
    df = log.to_dataframe()
    if suffix == ".csv":
        def write(tmp: Path) -> None:
            df.to_csv(tmp, index=False, float_format="%.9g", lineterminator="\n")
    elif suffix in (".parquet", ".pq"):
        def write(tmp: Path) -> None:
            table = pa.Table.from_pandas(df, preserve_index=False)
            pq.write_table(table, tmp, compression="zstd")
    else:
        raise LogFormatError(f"cannot write {suffix or '(no extension)'}", path=p,
                             hint="use .csv or .parquet")
    return write_atomic(p, write, force=force)

