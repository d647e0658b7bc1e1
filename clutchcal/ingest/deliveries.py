"""The delivery instants a writer emits: each signal at its own bus instants.

A :class:`~clutchcal.signals.Log` knows, per signal, the instants at which a new value
arrived (:attr:`~clutchcal.signals.Log.updates`). clutchcal's writers (CAN dumps, MCAP,
MDF4, a sparse CSV) emit a signal only then, with the value the log's raster holds for
that delivery (the sample it is fresh at, :meth:`~clutchcal.signals.Log.fresh`), so a
20 ms wheel speed on a 1 kHz raster is written every 20 ms and read back as such.
Signals without delivery instants are written at every raster sample.
"""

from __future__ import annotations

import numpy as np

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
