"""Provenance of a calibration: what it was computed from, reproducibly.

Everything here is deterministic (no clock, no host name), so identical inputs give a
byte-identical calibration file. Inputs are identified by the SHA-256 of their file
(as the reader recorded it in ``meta["sha256"]``) or, for logs that have no file (the
built-in simulation), of their signals.
"""

from __future__ import annotations

import hashlib
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clutchcal import __version__
from clutchcal.ingest.canonical import file_sha256
from clutchcal.params import Params
from clutchcal.signals import Log


def signals_sha256(log: Log) -> str:
    """SHA-256 over the time base and the signals (sorted by name), little-endian float64."""
    h = hashlib.sha256()
    for name in ("time", *sorted(log.names)):
        h.update(name.encode() + b"\0")
        h.update(np.ascontiguousarray(log[name], dtype="<f8").tobytes())
    return h.hexdigest()


def input_record(log: Log) -> dict[str, Any]:
    """One input: source, SHA-256 and what was hashed, format, samples, span."""
    meta = log.meta
    rec: dict[str, Any] = {"source": str(log.source)}
    sha = meta.get("sha256")
    if sha:
        rec.update(sha256=str(sha), hashed="file")
    elif Path(str(log.source)).is_file():
        rec.update(sha256=file_sha256(log.source), hashed="file")
    else:
        rec.update(sha256=signals_sha256(log), hashed="signals")
    rec["format"] = str(meta.get("format", "unknown"))
    for key in ("scenario", "seed", "rate"):
        if key in meta:
            v = meta[key]
            rec[key] = v if isinstance(v, (int, float, str)) else str(v)
    rec["samples"] = len(log)
    rec["seconds"] = round(log.duration, 6)
    return rec


def command_line(argv: Sequence[str]) -> str:
    """A shell-quoted command line."""
    return " ".join(shlex.quote(str(a)) for a in argv)


def build_provenance(logs: Sequence[Log], params: Params, *, command: str,
                     settings: dict[str, Any] | None = None,
                     files: Sequence[tuple[str, str | Path]] = (),
                     records: Sequence[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The ``[provenance]`` table.

    Parameters
    ----------
    logs
        The logs calibrated from, in order.
    params
        The parameters used (written whole, with their source).
    command
        The command line (see :func:`command_line`).
    settings
        Further choices that shaped the result (reference, holdout, ...).
    files
        Other input files as ``(role, path)``: the parameter file, channel map, DBC
        files; each is recorded with its SHA-256.
    records
        The logs' :func:`input_record`, made where they were read, instead of ``logs``.
    """
    out: dict[str, Any] = {
        "clutchcal_version": __version__,
        "command": command,
        "params_source": str(params.source),
    }
    if settings:
        out["settings"] = dict(settings)
    out["inputs"] = (list(records) if records is not None
                     else [input_record(lg) for lg in logs])
    if files:
        from clutchcal.ingest.dbc import dbc_file  # --dbc BUS=FILE: hash the file

        out["files"] = [{"role": role, "path": str(path),
                         "sha256": file_sha256(dbc_file(path) if role == "dbc" else path)}
                        for role, path in files]
    out["params"] = params.to_dict()
    return out
