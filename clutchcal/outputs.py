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

#: Rows formatted per block when writing CSV (bounds the memory of the text).
_CSV_BLOCK = 65536


def write_columns(path: str | Path, parts, *, force: bool, label: bool | None = None,
                  progress: bool = False) -> Path:
    """Write columns of float arrays as CSV or Parquet (by extension), atomically.

    The bytes are those of ``pandas.DataFrame.to_csv(index=False, float_format="%.9g")``
    and ``to_parquet(index=False)`` of the same frame (with several parts, of
    ``pandas.concat``; the tests hold them equal), written without building the frame:
    CSV rows are formatted by Python's ``%`` operator (``%.9g``, NaN as an empty field,
    as pandas does) block by block, Parquet columns go to Arrow without a copy.

    Parameters
    ----------
    path
        ``.csv``, or ``.parquet``/``.pq``.
    parts
        Sequence of ``(name, columns)``: ``columns`` maps a column name to a (n,) float
        array. With more than one part, a first column ``log`` holds each row's part
        name; the columns are the union in order of appearance, NaN where a part
        lacks one.
    force
        Overwrite an existing ``path``.
    label
        Write the ``log`` column (default: with more than one part).
    progress
        Show the rows written on stderr (a tqdm bar; the caller decides: on a terminal,
        in the process the user watches).
    """
    import numpy as np

    parts = [(name, dict(cols)) for name, cols in parts]
    names: list[str] = []
    for _, cols in parts:
        names += [c for c in cols if c not in names]
    for _, cols in parts:
        n = len(next(iter(cols.values())))
        for c in names:
            if c not in cols:
                cols[c] = np.full(n, np.nan)
    labelled = len(parts) > 1 if label is None else label
    check_frame_path(path)
    bar = _progress_bar(path, sum(len(next(iter(c.values()))) for _, c in parts), progress)
    try:
        if Path(path).suffix.lower() == ".csv":
            return write_atomic(path, lambda t: _write_csv(t, names, parts, labelled, bar),
                                force=force)
        out = write_atomic(path, lambda t: _write_parquet(t, names, parts, labelled),
                           force=force)
        bar.update(bar.total or 0)
        return out
    finally:
        bar.close()


class _NoBar:
    total = 0

    def update(self, n) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(path, rows: int, show: bool):
    if not show:
        return _NoBar()
    import sys

    from tqdm import tqdm

    return tqdm(total=rows, desc=f"writing {Path(path).name}", unit="row", unit_scale=True,
                file=sys.stderr, leave=False, dynamic_ncols=True)


def _csv_field(text: str) -> str:
    """``text`` as one CSV field, quoted as :mod:`csv` (and so pandas) quotes it."""
    import csv
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([text])
    return buf.getvalue()[:-1]


def _write_csv(tmp: Path, names: list[str], parts, labelled: bool, bar) -> None:
    row = ",".join(["%.9g"] * len(names)) + "\n"
    header = (["log"] if labelled else []) + names
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(",".join(_csv_field(h) for h in header) + "\n")
        for name, cols in parts:
            arrays = [cols[c] for c in names]
            prefix = _csv_field(str(name)) + "," if labelled else ""
            for s in range(0, len(arrays[0]), _CSV_BLOCK):
                text = "".join(map(row.__mod__, zip(*[a[s:s + _CSV_BLOCK].tolist()
                                                      for a in arrays])))
                text = text.replace("nan", "")   # only numbers here: NaN -> empty field
                if prefix:
                    text = prefix + text[:-1].replace("\n", "\n" + prefix) + "\n"
                f.write(text)
                bar.update(min(_CSV_BLOCK, len(arrays[0]) - s))


def _write_parquet(tmp: Path, names: list[str], parts, labelled: bool) -> None:
    import numpy as np
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    # the schema (and its pandas metadata) of the same frame, from its first row
    first = {c: parts[0][1][c][:1] for c in names}
    if labelled:
        first = {"log": [str(parts[0][0])], **first}
    schema = pa.Schema.from_pandas(pd.DataFrame(first), preserve_index=False)
    arrays = []
    if labelled:
        lengths = [len(cols[names[0]]) for _, cols in parts]
        labels = pa.array([str(name) for name, _ in parts], type=schema.field("log").type)
        arrays.append(labels.take(pa.array(np.repeat(np.arange(len(parts)), lengths))))
    for c in names:
        v = parts[0][1][c] if len(parts) == 1 else np.concatenate([p[1][c] for p in parts])
        arrays.append(pa.array(v, type=schema.field(c).type, from_pandas=True))  # NaN: null
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), tmp, compression="snappy")
