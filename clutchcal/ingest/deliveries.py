"""Delivery instants (:attr:`~clutchcal.signals.Log.updates`): where reading finds them,
and what clutchcal's writers emit.

Reading (:func:`~clutchcal.ingest.build.build_log`): a source's sample times are its
delivery instants when it has its own timestamps (CAN frames, MCAP messages, MDF
channel groups) or is a column of a sparse table (:func:`timed_sources`); a canonical
signal gets those of its sources (:func:`delivery_instants`); a source logged on a
uniform raster gives the time base (:func:`raster_source`).

Writing: a :class:`~clutchcal.signals.Log` knows, per signal, the instants at which a new value
arrived (:attr:`~clutchcal.signals.Log.updates`). clutchcal's writers (CAN dumps, MCAP,
MDF4, a sparse CSV) emit a signal only then, with the value the log's raster holds for
that delivery (the sample it is fresh at, :meth:`~clutchcal.signals.Log.fresh`), so a
20 ms wheel speed on a 1 kHz raster is written every 20 ms and read back as such.
Signals without delivery instants are written at every raster sample.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from clutchcal.ingest import resample as rs
from clutchcal.ingest.channel_map import SignalSpec
from clutchcal.ingest.sources import Series, Sources
from clutchcal.signals import TIME_TOLERANCE, Log


def delivery_rows(log: Log, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(instants [s], sample indices)`` at which to write ``name``.

    With delivery instants: within each segment, the last delivery before each sample
    that is fresh there (deliveries faster than the raster are decimated to the one
    whose value the sample holds), at its own instant; a segment whose first sample
    holds a value delivered before it (a sliced log) starts with that sample at its
    own time. Without: every sample at its time.
    """
    t = log.time
    u = log.updates.get(name)
    if u is None:
        idx = np.concatenate([np.arange(a, b) for a, b in log.segments if b > a]) \
            if log.segments else np.arange(t.shape[0])
        return t[idx], idx
    times, rows = [], []
    for a, b in log.segments:
        if b <= a:
            continue
        ts = t[a:b]
        before = ts[1] - ts[0] if b - a > 1 else 0.0
        lo = np.searchsorted(u, ts[0] - before + TIME_TOLERANCE, side="right")
        hi = np.searchsorted(u, ts[-1] + TIME_TOLERANCE, side="right")
        us = u[lo:hi]
        idx = np.searchsorted(ts, us - TIME_TOLERANCE, side="left")
        last = np.r_[idx[1:] != idx[:-1], True] if idx.shape[0] else idx.astype(bool)
        us, idx = us[last], idx[last]
        if not idx.shape[0] or idx[0] != 0:  # the first sample's value came earlier
            us, idx = np.r_[ts[0], us], np.r_[0, idx]
        times.append(us)
        rows.append(idx + a)
    if not times:
        return np.empty(0), np.empty(0, dtype=np.intp)
    return np.concatenate(times), np.concatenate(rows).astype(np.intp)


def message_rows(log: Log, names: list[str]
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """The instants of a message carrying ``names``, and per name the sample index
    whose value each instant carries; None when no name has delivery instants.

    A message has one cadence: it goes at the delivery rows of its first signal (in
    the DBC's order) with delivery instants, and every other signal rides along with
    the value of its latest delivery at or before each instant (a signal without instants:
    the sample the instant is fresh at). Signals of one message with the same instants
    (a simulated ECU's message) are each written at their own instants; with
    instants of their own (independent jitter), the file says when the message went.
    """
    timed = [n for n in names if n in log.updates]
    if not timed:
        return None
    rows = {n: delivery_rows(log, n) for n in timed}
    lead = timed[0]
    tu = rows[lead][0]
    own = np.clip(np.searchsorted(log.time, tu - TIME_TOLERANCE, side="left"), 0,
                  log.time.shape[0] - 1)
    out = {}
    for n in names:
        if n == lead:
            out[n] = rows[n][1]
        elif n in rows:
            ti, ii = rows[n]
            j = np.searchsorted(ti, tu + TIME_TOLERANCE, side="right") - 1
            out[n] = np.where(j >= 0, ii[np.clip(j, 0, None)], own)
        else:
            out[n] = own
    return tu, out


def instant_groups(log: Log, names: list[str]
                   ) -> list[tuple[list[str], np.ndarray, np.ndarray]]:
    """``names`` partitioned by their delivery rows: ``[(names, instants, sample
    indices)]``, in the order of first appearance; instants equal within
    :data:`TIME_TOLERANCE` are the same (a 10 ms signal of a 100 Hz log goes with the
    signals without delivery instants, written at every sample)."""
    groups: list[tuple[list[str], np.ndarray, np.ndarray]] = []
    for n in names:
        t, i = delivery_rows(log, n)
        for members, gt, gi in groups:   # the same instants, rounded differently
            if gt.shape == t.shape and np.array_equal(gi, i) \
                    and np.allclose(gt, t, rtol=0, atol=TIME_TOLERANCE):
                members.append(n)
                break
        else:
            groups.append(([n], t, i))
    return groups


#: A source whose steps are all equal within this share (a logger's or exporter's own
#: raster, not a bus's jittered frames) and within :data:`RASTER_MATCH` of the fastest
#: median step gives the time base its step and phase.
RASTER_UNIFORM = 1e-6
RASTER_MATCH = 0.02


def raster_source(clean: Mapping[str, Series], used: set[str], diffs, by_time,
                  dt: float, gap_factor: float) -> str | None:
    """The used source (the fastest, the first name of equals) sampled on a uniform
    raster of about ``dt`` (:data:`RASTER_UNIFORM`, :data:`RASTER_MATCH`), whose times
    the time base then keeps: a file that carries some signals on the recorder's
    raster and others at their jittered bus instants is read back on that raster, not
    on one drifting by the jittered median; None when there is none."""
    best = None
    for s in sorted(used):
        t = clean[s].time
        step = by_time[id(t)]
        if not (np.isfinite(step) and step > 0 and abs(step - dt) <= RASTER_MATCH * dt
                and t.shape[0] > 2):
            continue
        if rs.is_uniform(t, step, gap=gap_factor * step, tol=RASTER_UNIFORM,
                         d=diffs[id(t)]) and (best is None or step < best[1]):
            best = (s, step)
    return best[0] if best else None


#: A table column that is not finite on at least this share of the rows between its
#: first and last value is sparse (NaN between deliveries): the table then gives
#: delivery instants, each column its finite rows.
SPARSE_SHARE = 0.1


def timed_sources(sources: Sources, series: Mapping[str, Series], used: set[str]
                  ) -> frozenset[str]:
    """The used sources whose sample times are delivery instants: every source with
    its own timestamps (CAN frames, MCAP messages, MDF channel groups), and the columns
    of a sparse table (some column NaN between deliveries, :data:`SPARSE_SHARE`); none
    of a dense table (resampled by its exporter: its rows say nothing of the bus)."""
    if not sources.tabular:
        return frozenset(used)
    for s in used:
        with np.errstate(over="ignore", invalid="ignore"):
            if np.isfinite(np.sum(series[s].values)):   # every row finite: dense
                continue
        ok = np.isfinite(np.asarray(series[s].values, dtype=np.float64))
        idx = np.flatnonzero(ok)
        if idx.shape[0] > 1 and idx[-1] + 1 - idx[0] - idx.shape[0] \
                >= SPARSE_SHARE * (idx[-1] + 1 - idx[0]):
            return frozenset(used)
    return frozenset()


def delivery_instants(spec: SignalSpec, clean: Mapping[str, Series],
                      timed: frozenset[str], grid: np.ndarray) -> np.ndarray | None:
    """The instants [s] at which a canonical signal's sources delivered a new value,
    on the log's clock: the sample times of its source (the union of its sources'
    for an ``expr``), from the one held at the raster's first sample to its last; None
    when a source has no delivery instants (a dense table's column)."""
    srcs = spec.sources
    if not srcs or any(s not in timed for s in srcs):
        return None
    ts = [clean[s].time for s in srcs]
    u = ts[0] if len({id(t) for t in ts}) == 1 else np.unique(np.concatenate(ts))
    i0 = max(int(np.searchsorted(u, grid[0] + TIME_TOLERANCE, side="right")) - 1, 0)
    i1 = int(np.searchsorted(u, grid[-1] + TIME_TOLERANCE, side="right"))
    return u[i0:i1]
