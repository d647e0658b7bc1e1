"""A report's per-log analyses kept on disk, so that a report over many logs holds
only small things in memory.

``clutchcal report`` over N logs of one vehicle draws figures from every log (an
overview each, the worst events, the error distribution, the calibration fits). Held
in memory, the N analyses (each log and its estimates, tens of MB at 1 kHz) grow
with N. Instead, the job that analyses a log (on a worker, or here) writes the large
part of its :class:`~clutchcal.report.compute.LogResult` to a folder with
:func:`spill` and returns the result with stand-ins: :class:`StoredLog`,
:class:`StoredEstimates` and :class:`StoredArray` keep what the tables and the page
read (source, length, duration, segments, meta, signal and column names, C_i, ...)
and load the rest from the folder when a figure draws it. At most
:data:`CACHE_SIZE` loaded files are held at a time, so the calling process holds one
or two logs' arrays whatever N is. The error distribution streams over the logs'
error samples (:func:`errors_of`), written beside them.

The folder must be reachable by the process that builds the report (for a cluster:
a shared file system, as for the per-log outputs of ``clutchcal estimate``).

Nothing in the folder is code: each file is an ``.npz`` of plain numeric arrays plus
one JSON document (a string array) describing the rest of the object, read back with
``allow_pickle=False`` (:func:`write_tree`, :func:`read_tree`). Anyone who can write to
a shared folder can still change the numbers a report shows, but not run anything in
the process that reads them.
"""

from __future__ import annotations

import dataclasses
import json
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: Loaded files held at a time (a log and its estimates).
CACHE_SIZE = 2

_cache: OrderedDict[str, Any] = OrderedDict()


def load(path: str) -> Any:
    """The object stored in ``path`` (:func:`read_tree`, rebuilt as a
    :class:`~clutchcal.signals.Log` or a dict holding an
    :class:`~clutchcal.estimators.run.Estimates`), from a cache of the last
    :data:`CACHE_SIZE`."""
    if path in _cache:
        _cache.move_to_end(path)
        return _cache[path]
    obj = _rebuild(read_tree(path))
    _cache[path] = obj
    while len(_cache) > CACHE_SIZE:
        _cache.popitem(last=False)
    return obj


def clear_cache() -> None:
    """Forget the loaded files."""
    _cache.clear()


# -- files: numeric arrays and JSON, no pickles ------------------------------------

_TREE = "__tree__"


def _encode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    """``obj`` as JSON-ready values, its arrays moved into ``arrays``."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:           # no pickle: its items, as a list
            return [_encode(x, arrays) for x in obj.tolist()]
        key = f"a{len(arrays)}"
        arrays[key] = obj
        return {"__array__": key}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return {"__tuple__": [_encode(x, arrays) for x in obj]}
    if isinstance(obj, list):
        return [_encode(x, arrays) for x in obj]
    if isinstance(obj, Mapping):
        if all(isinstance(k, str) for k in obj):
            return {"__dict__": {k: _encode(v, arrays) for k, v in obj.items()}}
        return {"__items__": [[_encode(k, arrays), _encode(v, arrays)]
                              for k, v in obj.items()]}
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    # anything else (a date in a file's metadata, a path): its text, never its code
    return {"__text__": str(obj)}


def _decode(obj: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    if isinstance(obj, list):
        return [_decode(x, arrays) for x in obj]
    if isinstance(obj, dict):
        if "__array__" in obj:
            return arrays[obj["__array__"]]
        if "__tuple__" in obj:
            return tuple(_decode(x, arrays) for x in obj["__tuple__"])
        if "__items__" in obj:
            return {_decode(k, arrays): _decode(v, arrays) for k, v in obj["__items__"]}
        if "__text__" in obj:
            return obj["__text__"]
        return {k: _decode(v, arrays) for k, v in obj["__dict__"].items()}
    return obj


def write_tree(tree: Any, path: Path) -> str:
    """Write nested dicts, lists, tuples, numbers, strings and numeric arrays to
    ``path`` (an ``.npz``: the arrays, and the structure as a JSON string), atomically.
    Any other value (a date or a path in a log's metadata) is stored as its text."""
    arrays: dict[str, np.ndarray] = {}
    doc = json.dumps(_encode(tree, arrays), allow_nan=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays, **{_TREE: np.array(doc)})
    tmp.replace(path)
    return str(path)


def read_tree(path: str | Path) -> Any:
    """What :func:`write_tree` wrote; never unpickles (``allow_pickle=False``)."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != _TREE}
        doc = json.loads(str(z[_TREE]))
    return _decode(doc, arrays)


def _log_tree(log) -> dict[str, Any]:
    return {"kind": "log", "time": log.time, "signals": dict(log.signals),
            "units": dict(log.units), "source": log.source, "segments": log.segments,
            "meta": dict(log.meta), "updates": dict(log.updates)}


def _estimates_tree(est) -> dict[str, Any]:
    values = {f.name: getattr(est, f.name) for f in dataclasses.fields(est)}
    for name in ("columns", "meta", "causality", "engine_side"):
        values[name] = dict(values[name])
    return values


def _rebuild(tree: dict[str, Any]) -> Any:
    if tree.get("kind") == "log":
        from clutchcal.signals import Log

        return Log(tree["time"], tree["signals"], tree["units"], tree["source"],
                   tree["segments"], tree["meta"], tree.get("updates") or {})
    from clutchcal.estimators.run import _rebuild_estimates

    out = dict(tree)
    out.pop("kind")
    out["estimates"] = _rebuild_estimates(out["estimates"])
    return out


class _Stored:
    """Attributes not kept here are those of the object in the file (loaded)."""

    _file: str

    def _real(self):
        raise NotImplementedError

    def __getattr__(self, name: str):
        if name.startswith("_"):        # copy, pickle (to a worker) and the like: no loading
            raise AttributeError(name)
        return getattr(self._real(), name)


class StoredLog(_Stored):
    """Stands in for a :class:`~clutchcal.signals.Log` kept in a file: source, meta,
    segments, length, duration, time step, signal names and the input record are
    here; the signals are loaded when used."""

    def __init__(self, log, file: str, record: dict | None = None):
        self._file = file
        self.source = log.source
        self.meta = dict(log.meta)
        self.segments = tuple(log.segments)
        self.names = tuple(log.names)
        self.record = record
        self._n = len(log)
        self.duration = log.duration
        self.dt = log.dt if len(log) > 1 else 0.0

    def _real(self):
        return load(self._file)

    def __len__(self) -> int:
        return self._n

    def __contains__(self, name: object) -> bool:
        return name == "time" or name in self.names

    def __getitem__(self, name: str):
        return self._real()[name]


class StoredColumns(Mapping):
    """The estimate columns kept in a file: the names here, the arrays loaded."""

    def __init__(self, names, file: str):
        self._names = tuple(names)
        self._file = file

    def __getitem__(self, name: str):
        if name not in self._names:
            raise KeyError(name)
        return load(self._file)["estimates"].columns[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._names


class StoredEstimates(_Stored):
    """Stands in for :class:`~clutchcal.estimators.run.Estimates` kept in a file: the
    scalars, names and notes here, the columns (:class:`StoredColumns`) loaded."""

    def __init__(self, est, file: str, errors: str):
        self._file = file
        self.errors_file = errors
        self.columns = StoredColumns(est.columns, file)
        for name in ("reference_name", "source", "params_source", "torque_constant",
                     "torque_constant_source", "derivative", "segments", "notes"):
            setattr(self, name, getattr(est, name))
        self.causality = dict(est.causality)   # a plain dict: it goes back from a worker
        self.estimators = tuple(est.estimators)

    def _real(self):
        return load(self._file)["estimates"]

    @property
    def reference(self):
        return self.columns[self.reference_name] if self.reference_name else None


class StoredArray(_Stored):
    """A boolean per-sample array (window, degraded mask) kept in a file."""

    def __init__(self, file: str, key: str, shape):
        self._file, self._key, self.shape = file, key, tuple(shape)

    def _real(self):
        return load(self._file)[self._key]

    def __array__(self, dtype=None, copy=None):
        a = self._real()
        return a if dtype is None else a.astype(dtype)

    def __getitem__(self, index):
        return self._real()[index]

    def __len__(self) -> int:
        return self.shape[0]


def log_errors(result) -> dict[str, np.ndarray]:
    """Estimate − reference of each estimator of ``result`` over its evaluation window
    (finite or not, as the error distribution pools them); empty without a reference."""
    ref = result.estimates.reference
    if ref is None:
        return {}
    w = np.asarray(result.window)
    cols = result.estimates.columns
    return {k: cols[k][w] - ref[w] for k in result.estimators}


def errors_of(result) -> dict[str, np.ndarray]:
    """:func:`log_errors` of a result, read from its file when it was spilled."""
    path = getattr(result.estimates, "errors_file", None)
    if path is None:
        return log_errors(result)
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def spill(result, folder: str | Path, index: int, record: dict | None = None):
    """Write the large part of ``result`` (a :class:`LogResult`) under ``folder`` (as
    ``NNNNNN-log.npz``, ``NNNNNN-est.npz``, ``NNNNNN-err.npz``; ``index`` numbers the
    log) and return the result with :class:`StoredLog`, :class:`StoredEstimates` and
    :class:`StoredArray` stand-ins: a few kB whatever the log's length. ``record``:
    the log's input record (kept with it, so the page needs no file)."""
    folder = Path(folder)
    stem = f"{index:06d}"
    log_file = write_tree(_log_tree(result.log), folder / f"{stem}-log.npz")
    est_file = write_tree({"kind": "estimates",
                           "estimates": _estimates_tree(result.estimates),
                           "window": np.asarray(result.window),
                           "degraded": result.degraded}, folder / f"{stem}-est.npz")
    err_file = folder / f"{stem}-err.npz"
    tmp = folder / f"{stem}-err.tmp.npz"
    np.savez(tmp, **log_errors(result))
    tmp.replace(err_file)
    degraded = (None if result.degraded is None else
                StoredArray(est_file, "degraded", np.shape(result.degraded)))
    return dataclasses.replace(
        result, log=StoredLog(result.log, log_file, record),
        estimates=StoredEstimates(result.estimates, est_file, str(err_file)),
        window=StoredArray(est_file, "window", np.shape(result.window)), degraded=degraded)
