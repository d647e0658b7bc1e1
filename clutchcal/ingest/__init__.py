"""Reading logs into canonical :class:`~clutchcal.signals.Log` objects.

:func:`read_log` chooses the reader by the file's extension. One module per format
family; each ``read_*`` takes a path and returns a :class:`Log` whose signals are
canonical names in SI units.
"""

from __future__ import annotations

from pathlib import Path

from clutchcal.errors import LogFormatError
from clutchcal.ingest.canonical import read_canonical, write_canonical
from clutchcal.signals import Log

__all__ = ["read_log", "read_canonical", "write_canonical"]


def read_log(path: str | Path, *, channel_map=None, dbc=(), params=None) -> Log:
    """Read one log file of any supported format into canonical signals.

    Parameters
    ----------
    path
        The log file.
    channel_map
        A channel map (path or parsed) naming how the log's sources become canonical
        signals; ``None`` takes same-named sources.
    dbc
        DBC files for CAN logs.
    params
        The vehicle parameters (the wheel radius converts linear wheel speeds).
    """
    p = Path(path)
    if not p.exists():
        raise LogFormatError("no such file", path=p)
    if p.is_dir():
        raise LogFormatError("is a folder, not a log file", path=p)
    suffix = p.suffix.lower()
    if suffix in (".csv", ".parquet", ".pq"):
        return read_canonical(p)
    raise LogFormatError(f"unsupported log format {suffix or '(no extension)'}", path=p,
                         hint="supported: .csv, .parquet")
