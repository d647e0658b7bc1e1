"""Writing a :class:`Log` in the format its extension names."""

from __future__ import annotations

from pathlib import Path

from clutchcal.errors import LogFormatError
from clutchcal.ingest.canonical import write_canonical
from clutchcal.signals import Log


def write_log(log: Log, path: str | Path, *, force: bool = False) -> Path:
    """Write ``log`` as canonical CSV or Parquet (by extension)."""
    p = Path(path)
    if p.suffix.lower() in (".csv", ".parquet", ".pq"):
        return write_canonical(log, p, force=force)
    raise LogFormatError(f"cannot write {p.suffix or '(no extension)'} logs", path=p,
                         hint="use .csv or .parquet")
