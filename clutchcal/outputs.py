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
