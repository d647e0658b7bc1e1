"""Writing a :class:`Log` in the format its extension names.

``.csv`` ``.parquet``: canonical tables; ``.log`` (candump) ``.asc`` ``.blf`` ``.trc``:
CAN dumps encoded with the project DBC; ``.mcap``: JSON, protobuf or ROS 2 messages; ``.mf4``: MDF4
(needs ``clutchcal[mdf]``).

A log's ``segments`` are stored only implicitly: CAN dumps, MCAP and MDF4 carry no
segment list, and the canonical tables none either. Samples are written only inside the
segments, so a gap is a jump in the timestamps, and reading finds it again
(:func:`clutchcal.ingest.build.build_log`: a step longer than ``GAP_FACTOR`` = 5 raster
steps, and than the source's own median step, starts a new segment). Gaps shorter than
that are interpolated over.
"""

from __future__ import annotations

from pathlib import Path

from clutchcal.errors import LogFormatError
from clutchcal.ingest.canonical import write_canonical
from clutchcal.signals import Log

_CAN = {".log": "candump", ".asc": "asc", ".blf": "blf", ".trc": "trc"}


def write_log(log: Log, path: str | Path, *, force: bool = False,
              encoding: str | None = None) -> Path:
    """Write ``log`` in the format of the extension of ``path`` (atomically).

    ``encoding`` chooses the message encoding of an ``.mcap`` file: ``"json"`` (the
    default), ``"protobuf"`` or ``"ros2"``; other formats take none.
    """
    p = check_log_path(path, encoding)
    suffix = p.suffix.lower()
    if suffix in (".csv", ".parquet", ".pq"):
        return write_canonical(log, p, force=force)
    if suffix in _CAN:
        from clutchcal.ingest.can import write_can_log
        return write_can_log(log, p, force=force, fmt=_CAN[suffix])
    if suffix == ".mcap":
        from clutchcal.ingest.mcap_write import write_mcap
        return write_mcap(log, p, force=force, encoding=encoding or "json")
    from clutchcal.ingest.mdf import write_mdf
    return write_mdf(log, p, force=force)


_WRITABLE = (".csv", ".parquet", ".pq", *_CAN, ".mcap", ".mf4", ".mdf")


def check_log_path(path: str | Path, encoding: str | None = None) -> Path:
    """``path`` as a :class:`Path` if :func:`write_log` can write it (with
    ``encoding``), else the :class:`LogFormatError` it would raise: for checking an
    output before the work that fills it."""
    p = Path(path)
    suffix = p.suffix.lower()
    if encoding is not None and suffix != ".mcap":
        raise LogFormatError(f"a message encoding is for .mcap logs, not {suffix}", path=p)
    if suffix not in _WRITABLE:
        raise LogFormatError(f"cannot write {p.suffix or '(no extension)'} logs", path=p,
                             hint="use .csv, .parquet, .log, .asc, .blf, .trc, .mcap or .mf4")
    return p
