"""Canonical signals and the :class:`Log` container.

This module is the single source of truth for the names, units and meanings of the
signals that clutchcal computes with (docs/reference/conventions.md, "Canonical signals"). Every reader
maps a log's own names onto these; every estimator reads only these. All values are
SI: rad/s, N m, s, rad, m/s; flags are 0/1 floats; enums are small integers stored as
floats.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from clutchcal.errors import LogFormatError, MissingSignalsError

if TYPE_CHECKING:
    import pandas as pd   # imported where frames are made: 0.3-0.9 s a fresh process

CONTINUOUS, FLAG, ENUM = "continuous", "flag", "enum"


@dataclass(frozen=True)
class Signal:
    """Description of one canonical signal.

    Attributes
    ----------
    name : canonical name, also the column name of a canonical CSV
    unit : SI unit of the stored values
    kind : ``"continuous"`` (interpolated linearly from a dense table, held between the
        deliveries of a source with delivery instants), ``"flag"`` or ``"enum"``
        (held at the previous value when resampled)
    symbol : the paper's symbol, where it has one
    description : what the signal means
    """

    name: str
    unit: str
    kind: str
    symbol: str
    description: str


_TABLE = [
    ("time", "s", CONTINUOUS, "t", "strictly increasing timestamps"),
    ("engine_speed", "rad/s", CONTINUOUS, "ω_e", "engine (crankshaft) speed"),
    ("motor_speed", "rad/s", CONTINUOUS, "ω_m", "drive motor speed"),
    ("input_shaft1_speed", "rad/s", CONTINUOUS, "ω_c1", "DCT input shaft 1 (odd gears) speed"),
    ("input_shaft2_speed", "rad/s", CONTINUOUS, "ω_c2", "DCT input shaft 2 (even gears) speed"),
    ("wheel_speed", "rad/s", CONTINUOUS, "ω_w", "driven-axle mean wheel speed"),
    ("engine_torque_nominal", "N*m", CONTINUOUS, "T'_e,n",
     "raw net engine torque reported by the engine ECU"),
    ("motor_torque", "N*m", CONTINUOUS, "T_m", "drive motor torque"),
    ("clutch_torque_nominal", "N*m", CONTINUOUS, "T_ec,n",
     "engine clutch capacity predicted by the actuator map (>= 0)"),
    ("gear", "-", ENUM, "", "engaged gear, 0 = neutral"),
    ("clutch1_engaged", "-", FLAG, "", "DCT clutch 1 engaged"),
    ("clutch2_engaged", "-", FLAG, "", "DCT clutch 2 engaged"),
    ("engine_clutch_state", "-", ENUM, "", "engine clutch: 0 open, 1 slipping, 2 locked"),
    ("brake_active", "-", FLAG, "", "service brake applied"),
    ("abs_active", "-", FLAG, "", "ABS intervening"),
    ("tcs_active", "-", FLAG, "", "traction control intervening"),
    ("flywheel_torque_raw", "N*m", CONTINUOUS, "",
     "flywheel torque sensor, before inertia compensation"),
    ("clutch_torque_true", "N*m", CONTINUOUS, "T_ec",
     "true engine clutch torque (simulated logs only)"),
    ("road_grade", "rad", CONTINUOUS, "θ_road", "road grade angle"),
    ("vehicle_speed", "m/s", CONTINUOUS, "v_x", "vehicle speed"),
    ("soc", "-", CONTINUOUS, "", "battery state of charge, 0-1"),
    ("throttle", "-", CONTINUOUS, "α_th", "accelerator pedal, 0-1"),
    ("brake_pedal", "-", CONTINUOUS, "", "brake pedal, 0-1"),
]

#: Canonical signals by name, in the order of an estimate file's columns.
SIGNALS: Mapping[str, Signal] = MappingProxyType({r[0]: Signal(*r) for r in _TABLE})

#: Two instants closer than this are the same [s] (bus delivery instants against the
#: raster: ``k * period`` and ``i / rate`` round differently).
TIME_TOLERANCE = 1e-9

#: Engine clutch states of ``engine_clutch_state``.
CLUTCH_OPEN, CLUTCH_SLIPPING, CLUTCH_LOCKED = 0, 1, 2


def is_held(name: str) -> bool:
    """True for flags and enums: resampled by holding the previous value."""
    sig = SIGNALS.get(name)
    return sig is not None and sig.kind in (FLAG, ENUM)


def runs(mask: np.ndarray, segments: tuple[tuple[int, int], ...] = ()
         ) -> list[tuple[int, int]]:
    """Index ranges ``[i0, i1)`` of contiguous True samples, never across a segment gap."""
    mask = np.asarray(mask, dtype=bool)
    segs = segments or ((0, mask.size),)
    out = []
    for a, b in segs:
        d = np.diff(np.r_[0, mask[a:b].astype(np.int8), 0])
        starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        out += [(a + int(s), a + int(e)) for s, e in zip(starts, stops)]
    return out


def quantization_step(changes: np.ndarray) -> float:
    """The quantization step q of a signal from its changes between new values (> 0
    where it changed) [its unit], or 0 when they do not look quantized: the one
    definition used by the reverse path's filter sizing, the Kalman filter's
    measurement noise and the calibration's sensor identification.

    q0, the 2nd percentile of the changes, is refined to the mean of those within
    0.5-1.5 q0; the signal counts as quantized when 90 % of the changes are whole
    multiples of it (within 0.1 q), and q is then the least-squares step over all of
    them, sum |Δx| / sum round(|Δx| / q).
    """
    d = np.abs(np.asarray(changes, dtype=np.float64))
    d = d[np.isfinite(d) & (d > 1e-12)]
    if d.size < 10:
        return 0.0
    q0 = float(np.quantile(d, 0.02))
    near = d[(d > 0.5 * q0) & (d < 1.5 * q0)]
    q = float(np.mean(near)) if near.size else q0
    ratio = d / q
    if np.mean(np.abs(ratio - np.rint(ratio)) < 0.1) < 0.9:
        return 0.0
    return float(np.sum(d) / np.sum(np.rint(ratio)))


def segment_dt(t: np.ndarray) -> float:
    """Mean sample interval of one segment's times ``t`` [s] (ingest resamples each
    segment onto a uniform grid; 0.01 for a single sample)."""
    return float((t[-1] - t[0]) / (t.shape[0] - 1)) if t.shape[0] > 1 else 0.01


def log_dt(log: Log) -> float:
    """Mean sample interval within the log's segments [s]: the gaps between segments
    are not sample intervals (0.01 if no segment has two samples)."""
    span = steps = 0.0
    for s, e in log.segments:
        if e - s > 1:
            span += float(log.time[e - 1] - log.time[s])
            steps += e - s - 1
    return span / steps if steps else 0.01


@dataclass(frozen=True)
class Log:
    """Signals of one log on one time base.

    Attributes
    ----------
    time : (n,) float64 [s], strictly increasing
    signals : mapping name -> (n,) float64 array; canonical names in SI units, other
        names (kept from the source) in ``units``
    units : mapping name -> unit string, for every signal
    source : where the log came from (a path, or a description such as
        ``"simulated: paper, seed 1"``)
    segments : ``(start, stop)`` index ranges of contiguous data; estimators restart
        at each segment start (gaps in the log separate them)
    meta : provenance and facts about the log (format, SHA-256, simulator truth, ...)
    updates : mapping name -> sorted (k,) float64 array [s], on the clock of ``time``:
        the instants at which the log delivered a new value of that signal (bus frame
        times, MCAP log times, a file's own sample times), kept through resampling.
        A signal without an entry has no known delivery instants (a file resampled by
        its exporter); :meth:`fresh` and :meth:`update_period` say None for it, and a
        consumer falls back to a given or identified update period.
    """

    time: np.ndarray
    signals: Mapping[str, np.ndarray]
    units: Mapping[str, str] = field(default_factory=dict)
    source: str = "<memory>"
    segments: tuple[tuple[int, int], ...] = ()
    meta: Mapping[str, Any] = field(default_factory=dict)
    updates: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # read-only views: no copy, and the caller's own arrays stay writeable
        t = np.ascontiguousarray(self.time, dtype=np.float64).view()
        n = t.shape[0]
        if t.ndim != 1:
            raise LogFormatError("time must be one-dimensional", path=self.source)
        if n > 1 and not np.all(np.diff(t) > 0):
            raise LogFormatError("time is not strictly increasing", path=self.source)
        sigs = {}
        for k, v in self.signals.items():
            a = np.ascontiguousarray(v, dtype=np.float64).view()
            if a.shape != (n,):
                raise LogFormatError(
                    f"signal {k} has {a.shape[0] if a.ndim else 0} samples, time has {n}",
                    path=self.source)
            a.setflags(write=False)
            sigs[k] = a
        t.setflags(write=False)
        units = {k: SIGNALS[k].unit if k in SIGNALS else "" for k in sigs}
        units.update({k: u for k, u in self.units.items() if k in sigs})
        segs = tuple((int(a), int(b)) for a, b in self.segments) or ((0, n),)
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "signals", MappingProxyType(sigs))
        object.__setattr__(self, "units", MappingProxyType(units))
        object.__setattr__(self, "segments", segs)
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))
        upd = {}
        for k, v in self.updates.items():
            if k not in sigs:
                continue
            u = np.ascontiguousarray(v, dtype=np.float64).view()
            if u.ndim != 1 or (u.shape[0] > 1 and np.any(np.diff(u) < 0)):
                raise LogFormatError(f"update instants of {k} are not a sorted 1-d array",
                                     path=self.source)
            u.setflags(write=False)
            upd[k] = u
        object.__setattr__(self, "updates", MappingProxyType(upd))

    def __reduce__(self):
        # read-only mapping views do not pickle: rebuild from plain dicts (for workers)
        return (Log, (self.time, dict(self.signals), dict(self.units), self.source,
                      self.segments, dict(self.meta), dict(self.updates)))

    # -- access -------------------------------------------------------------------
    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        try:
            return self.signals[name]
        except KeyError:
            raise MissingSignalsError([name], needed_by="this computation",
                                      path=self.source) from None

    def __contains__(self, name: object) -> bool:
        return name == "time" or name in self.signals

    def __len__(self) -> int:
        return self.time.shape[0]

    def get(self, name: str, default: float | np.ndarray | None = None) -> np.ndarray | None:
        """The signal, or ``default`` broadcast to the time base (None stays None)."""
        if name in self:
            return self[name]
        if default is None:
            return None
        return np.broadcast_to(np.asarray(default, dtype=np.float64), self.time.shape)

    def require(self, names: Iterable[str], *, needed_by: str) -> None:
        """Raise :class:`MissingSignalsError` listing every name the log lacks."""
        missing = [n for n in names if n not in self]
        if missing:
            raise MissingSignalsError(missing, needed_by=needed_by, path=self.source)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the signals held (without ``time``)."""
        return tuple(self.signals)

    @property
    def duration(self) -> float:
        """Time span [s]."""
        return float(self.time[-1] - self.time[0]) if len(self) > 1 else 0.0

    @property
    def dt(self) -> float:
        """Median sample interval [s]."""
        return float(np.median(np.diff(self.time))) if len(self) > 1 else float("nan")

    # -- derived logs ---------------------------------------------------------------
    def with_signals(self, **new: np.ndarray) -> Log:
        """A copy with signals added or replaced."""
        sigs = dict(self.signals)
        sigs.update(new)
        upd = {k: v for k, v in self.updates.items() if k not in new}
        return Log(self.time, sigs, dict(self.units), self.source, self.segments, self.meta,
                   upd)

    def slice(self, start: int, stop: int) -> Log:
        """Samples ``start:stop``, with the segments cut to fit."""
        segs = tuple((max(a, start) - start, min(b, stop) - start)
                     for a, b in self.segments if b > start and a < stop)
        t = self.time[start:stop]
        upd = {}
        if t.shape[0]:
            for k, u in self.updates.items():
                # the deliveries the slice's samples hold: from the one held at its first
                # sample (delivered at or before it) to its last sample
                i0 = max(int(np.searchsorted(u, t[0], side="right")) - 1, 0)
                i1 = int(np.searchsorted(u, t[-1], side="right"))
                upd[k] = u[i0:i1]
        return Log(t, {k: v[start:stop] for k, v in self.signals.items()},
                   dict(self.units), self.source, segs, self.meta, upd)

    # -- bus timing -------------------------------------------------------------------
    def fresh(self, name: str) -> np.ndarray | None:
        """(n,) bool: True at the samples where the log delivered a new value of ``name``
        since the previous sample (a delivery in ``(time[i-1], time[i]]``; at the first
        sample, within one sample interval before it), or None without delivery
        instants.

        This is the "new measurement" mask of every estimator and calibration: a held
        sample on the raster is not a measurement, whatever its value.
        """
        u = self.updates.get(name)
        if u is None:
            return None
        n = len(self)
        out = np.zeros(n, dtype=bool)
        if n == 0 or u.shape[0] == 0:
            return out
        t0 = self.time[0] - (self.time[1] - self.time[0] if n > 1 else 0.0)
        u = u[u > t0 + TIME_TOLERANCE]                     # held from before: not new
        # first sample at or after (a delivery within TIME_TOLERANCE of a sample is at
        # it: k * period and i / rate are the same instant, rounded differently)
        idx = np.searchsorted(self.time, u - TIME_TOLERANCE, side="left")
        out[idx[idx < n]] = True
        return out

    def update_period(self, name: str) -> float | None:
        """Median interval between the deliveries of ``name`` [s] (None without
        delivery instants or with fewer than two)."""
        u = self.updates.get(name)
        if u is None or u.shape[0] < 2:
            return None
        d = np.diff(u)
        d = d[d > 0]
        return float(np.median(d)) if d.size else None

    # -- pandas -----------------------------------------------------------------------
    def to_dataframe(self) -> pd.DataFrame:
        """Columns ``time`` then the signals, canonical ones first in :data:`SIGNALS` order."""
        order = [n for n in SIGNALS if n in self.signals and n != "time"]
        order += [n for n in self.signals if n not in SIGNALS]
        cols = {"time": self.time}
        cols.update({n: self.signals[n] for n in order})
        import pandas as pd

        return pd.DataFrame(cols)

    @classmethod
    def from_dataframe(cls, df: pd.DataFrame, *, source: str = "<memory>",
                       meta: Mapping[str, Any] | None = None,
                       units: Mapping[str, str] | None = None) -> Log:
        """Build a log from a frame with a ``time`` column and one column per signal."""
        if "time" not in df.columns:
            raise LogFormatError("no 'time' column", path=source,
                                 hint="a canonical log has a column named time [s]")
        import pandas as pd

        cols = {}
        for c in df.columns:
            try:
                cols[str(c)] = pd.to_numeric(df[c], errors="raise").to_numpy(np.float64)
            except (ValueError, TypeError):
                raise LogFormatError(f"column {c!r} is not numeric", path=source) from None
        time = cols.pop("time")
        return cls(time, cols, dict(units or {}), source, (), dict(meta or {}))

    def describe(self) -> str:
        """One line: source, samples, span, rate."""
        return (f"{self.source}: {len(self)} samples, {self.duration:.1f} s"
                f" at {1 / self.dt:.0f} Hz, {len(self.signals)} signals")
