"""Canonical CSV and Parquet: a ``time`` column and one column per canonical signal.

Reading goes through the general reader (:func:`clutchcal.ingest.read_log`); CSV is
written with a fixed float format (``%.9g``), so the same log gives byte-identical
files. Also home of :func:`file_sha256`, the hash every reader records.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from clutchcal.errors import LogFormatError
from clutchcal.outputs import write_atomic
from clutchcal.signals import Log


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_canonical(path: str | Path) -> Log:
    """Read a canonical CSV or Parquet log (columns named as in ``SIGNALS``): the
    general reader :func:`clutchcal.ingest.read_log` with no channel map."""
    from clutchcal.ingest import read_log

    return read_log(path)


def write_canonical(log: Log, path: str | Path, *, force: bool = False,
                    sparse: bool = False) -> Path:
    """Write ``log`` as canonical CSV or Parquet, chosen by the extension.

    ``sparse``: a signal with delivery instants (:attr:`Log.updates`) is written only
    at the samples where it is fresh (:meth:`Log.fresh`), empty (NaN) between, so that
    reading gives its delivery instants back (on the raster); dense (the default), a
    table says nothing of them."""
    p = Path(path)
    suffix = p.suffix.lower()
    df = log.to_dataframe()
    if sparse:
        import numpy as np

        for name in log.updates:
            df[name] = np.where(log.fresh(name), df[name].to_numpy(), np.nan)
    if suffix == ".csv":
        def write(tmp: Path) -> None:
            df.to_csv(tmp, index=False, float_format="%.9g", lineterminator="\n")
    elif suffix in (".parquet", ".pq"):
        def write(tmp: Path) -> None:
            import pyarrow as pa   # (not imported by the readers that do not need it)
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(df, preserve_index=False)
            pq.write_table(table, tmp, compression="zstd")
    else:
        raise LogFormatError(f"cannot write {suffix or '(no extension)'}", path=p,
                             hint="use .csv or .parquet")
    return write_atomic(p, write, force=force)

