"""Writing outputs: atomically, and never over an existing file without ``force``.

Every output is first written to a temporary file beside the target and then renamed
onto it, so a reader never sees half a file and an interrupted run leaves nothing.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from clutchcal.errors import ClutchcalError, OutputExistsError


def check_writable(path: str | Path, *, force: bool) -> Path:
    """Raise :class:`OutputExistsError` if ``path`` exists and ``force`` is false, and a
    :class:`ClutchcalError` if it is a folder or its folder does not exist."""
    p = Path(path)
    if p.is_dir():
        raise ClutchcalError("is a folder, not a file to write", path=p)
    if p.exists() and not force:
        raise OutputExistsError(p)
    if not p.parent.exists():
        raise ClutchcalError("output folder does not exist", path=p.parent)
    return p


def write_atomic(path: str | Path, write: Callable[[Path], None], *, force: bool) -> Path:
    """Call ``write(tmp_path)`` and rename the result onto ``path``.

    Parameters
    ----------
    path
        The output file.
    write
        Writes the whole content to the path it is given.
    force
        Overwrite an existing ``path``.
    """
    p = check_writable(path, force=force)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as e:      # e.g. a read-only folder
        raise ClutchcalError(f"cannot write: {e.strerror or e}", path=p) from None
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise ClutchcalError(f"cannot write: {e.strerror or e}", path=p) from None
        raise
    return p


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | Path, text: str, *, force: bool) -> Path:
    """Write ``text`` (UTF-8) atomically."""
    return write_atomic(path, lambda t: t.write_text(text, encoding="utf-8"), force=force)


def write_bytes_atomic(path: str | Path, data: bytes, *, force: bool) -> Path:
    """Write ``data`` atomically."""
    return write_atomic(path, lambda t: t.write_bytes(data), force=force)


# -- estimate frames ---------------------------------------------------------------------

#: Suffixes of the estimate frames ``clutchcal estimate`` writes.
FRAME_SUFFIXES = (".csv", ".parquet", ".pq")
#: How floats are written in CSV estimate frames (round-trips to 9 significant digits).
CSV_FLOAT_FORMAT = "%.9g"


def check_frame_path(path: str | Path) -> Path:
    """Raise a :class:`ClutchcalError` unless ``path`` names a .csv or .parquet file."""
    p = Path(path)
    if p.suffix.lower() not in FRAME_SUFFIXES:
        raise ClutchcalError("unsupported output format", path=p, hint="use .csv or .parquet")
    return p


#: Rows written per step of the progress bar.
_CHUNK_ROWS = 200_000


def write_frame(df, path: str | Path, *, force: bool, progress: bool = False) -> Path:
    """Write a frame of estimates as CSV or Parquet (by suffix), atomically.

    ``progress`` shows a tqdm bar on stderr (the caller decides: on a terminal, in the
    process the user watches); a CSV is then written in chunks, the same bytes."""
    p = check_frame_path(path)
    csv = p.suffix.lower() == ".csv"
    if not progress:
        if csv:
            return write_atomic(p, lambda t: df.to_csv(t, index=False,
                                                       float_format=CSV_FLOAT_FORMAT),
                                force=force)
        return write_atomic(p, lambda t: df.to_parquet(t, index=False), force=force)
    import sys

    from tqdm import tqdm

    with tqdm(total=len(df), desc=f"writing {p.name}", unit="row", unit_scale=True,
              file=sys.stderr, leave=False, dynamic_ncols=True) as bar:
        def write(t: Path) -> None:
            if not csv:
                df.to_parquet(t, index=False)
                bar.update(len(df))
                return
            with open(t, "w", newline="") as f:
                for a in range(0, max(len(df), 1), _CHUNK_ROWS):
                    part = df.iloc[a:a + _CHUNK_ROWS]
                    part.to_csv(f, index=False, header=a == 0, float_format=CSV_FLOAT_FORMAT)
                    bar.update(len(part))

        return write_atomic(p, write, force=force)


def concat_frames(parts: list[Path], path: str | Path, *, force: bool) -> Path:
    """Join frames written by :func:`write_frame` (one per log, in order) into one
    file at ``path``, atomically, holding one part in memory at a time.

    CSV parts with the same header are joined byte for byte (the header once); where
    the columns differ (a log that lacked the signals of an estimator), every part is
    re-read and written with the union of the columns, in the order they first
    appear, missing values empty — what ``pandas.concat`` of the frames would give.
    Parquet parts are written as one row group each, with the union schema.
    """
    import shutil

    p = check_frame_path(path)
    if len(parts) == 1:
        check_writable(p, force=force)
        os.replace(parts[0], p)
        return p
    if p.suffix.lower() == ".csv":
        headers = []
        for part in parts:
            with open(part, "rb") as f:
                headers.append(f.readline())
        if len(set(headers)) == 1:
            def join(tmp: Path) -> None:
                with open(tmp, "wb") as out:
                    for i, part in enumerate(parts):
                        with open(part, "rb") as f:
                            if i:
                                f.readline()
                            shutil.copyfileobj(f, out, 1 << 20)
            return write_atomic(p, join, force=force)
        import io

        import pandas as pd

        columns = list(dict.fromkeys(
            c for h in headers for c in pd.read_csv(io.StringIO(h.decode()), nrows=0)))

        def realign(tmp: Path) -> None:
            with open(tmp, "w", encoding="utf-8", newline="") as out:
                for i, part in enumerate(parts):
                    df = pd.read_csv(part, dtype={"log": str}).reindex(columns=columns)
                    df.to_csv(out, index=False, header=i == 0,
                              float_format=CSV_FLOAT_FORMAT)
        return write_atomic(p, realign, force=force)
    import pyarrow as pa
    import pyarrow.parquet as pq

    schemas = [pq.read_schema(part) for part in parts]
    fields: dict[str, pa.Field] = {}
    for s in schemas:
        for f in s:
            fields.setdefault(f.name, f)
    same = all(s.equals(schemas[0]) for s in schemas)
    schema = pa.schema(list(fields.values()), metadata=schemas[0].metadata if same else None)

    def join_parquet(tmp: Path) -> None:
        with pq.ParquetWriter(tmp, schema) as writer:
            for part in parts:
                table = pq.read_table(part)
                cols = [table.column(f.name) if f.name in table.column_names
                        else pa.nulls(table.num_rows, f.type) for f in schema]
                writer.write_table(pa.Table.from_arrays(cols, schema=schema))
    return write_atomic(p, join_parquet, force=force)
