"""One time base: cleaning timestamps, a common raster, gaps, interpolation.

Pure functions over arrays. Continuous signals are interpolated linearly; flags, gears
and enums hold their previous value (as asammdf's ``interpolation_mode`` 0 does). A gap
is a time step longer than ``gap_factor`` times the raster step (and the source's own
median step): raster points inside a gap are left out, and the contiguous index ranges
between gaps become the log's ``segments``, where estimators restart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a step longer than this many raster (and source) steps is a gap
GAP_FACTOR = 5.0


@dataclass(frozen=True)
class TimeFix:
    """How raw timestamps were repaired.

    Attributes
    ----------
    order : indices that sort the kept samples into strictly increasing time
    backward : how many timestamps were earlier than the one before (sorted)
    duplicate : how many repeated an earlier timestamp (dropped, the first kept)
    invalid : how many were not finite (dropped)
    """

    order: np.ndarray
    backward: int
    duplicate: int
    invalid: int


def fix_time(t: np.ndarray) -> TimeFix:
    """Indices that make ``t`` strictly increasing: sort (stable), drop repeats and nan.

    (Differences of damaged times, inf - inf or 1e308 - -1e308, are only compared here:
    numpy's invalid and overflow warnings are not wanted, the counts say what was done.)
    """
    with np.errstate(invalid="ignore", over="ignore"):
        return _fix_time(np.asarray(t, dtype=np.float64))


def _fix_time(t: np.ndarray) -> TimeFix:
    n = t.shape[0]
    if n and np.isfinite(t[0]) and np.isfinite(t[-1]) and bool((np.diff(t) > 0).all()):
        return TimeFix(np.arange(n), 0, 0, 0)  # already clean (finite: increasing)
    finite = np.isfinite(t)
    idx = np.flatnonzero(finite)
    tf = t[idx]
    backward = int(np.count_nonzero(np.diff(tf) < 0))
    if backward:
        idx = idx[np.argsort(tf, kind="stable")]
        tf = t[idx]
    keep = np.ones(tf.shape[0], dtype=bool)
    keep[1:] = np.diff(tf) > 0
    dup = int(tf.shape[0] - keep.sum())
    if dup:
        idx = idx[keep]
    return TimeFix(idx, backward, dup, int(t.shape[0] - finite.sum()))


def gap_intervals(t: np.ndarray, threshold: float, *,
                  d: np.ndarray | None = None) -> np.ndarray:
    """(k, 2) array of ``(t_before, t_after)`` around steps longer than ``threshold``
    (``d``: ``np.diff(t)`` if known)."""
    if t.shape[0] < 2:
        return np.empty((0, 2))
    d = np.diff(t) if d is None else d
    i = np.flatnonzero(d > threshold)
    return np.column_stack([t[i], t[i + 1]])


def raster_steps(start: float, stop: float, dt: float, gaps: np.ndarray
                 ) -> tuple[int, list[tuple[int, int]]]:
    """The ``k`` ranges of :func:`raster` between the gaps (with a step of margin each
    side, then filtered exactly), and how many steps they hold: what a raster costs,
    known before it is made."""
    n = int(np.floor((stop - start) / dt + 1e-9)) + 1 if stop >= start else 0
    if not gaps.size or n <= 0:
        return max(n, 0), [(0, max(n, 0))]
    g = gaps[np.argsort(gaps[:, 0], kind="stable")]
    pieces, lo = [], start
    for a, b in g.tolist():
        if a >= lo:   # (the gap's own ends are outside it)
            pieces.append((lo, a))
        lo = max(lo, b)
    pieces.append((lo, stop))
    ranges = []
    for a, b in pieces:
        k0 = max(int(np.floor((a - start) / dt)) - 1, 0)
        k1 = min(int(np.ceil((b - start) / dt)) + 2, n)
        if k1 > k0:
            if ranges and k0 <= ranges[-1][1]:
                ranges[-1] = (ranges[-1][0], max(ranges[-1][1], k1))
            else:
                ranges.append((k0, k1))
    return sum(b - a for a, b in ranges), ranges


def raster(start: float, stop: float, dt: float, gaps: np.ndarray) -> np.ndarray:
    """Uniform times ``start + k dt`` up to ``stop``, without those inside a gap (made
    only between the gaps: a long gap costs nothing)."""
    _, ranges = raster_steps(start, stop, dt, gaps)
    k = np.concatenate([np.arange(a, b) for a, b in ranges]) if ranges else np.arange(0)
    grid = start + dt * k
    if gaps.size:
        grid = grid[~inside(grid, gaps)]
    return grid


def inside(t: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """True where ``t`` lies strictly inside one of the ``(a, b)`` gap intervals."""
    if not gaps.size:
        return np.zeros(t.shape, dtype=bool)
    order = np.argsort(gaps[:, 0])
    a, b = gaps[order, 0], gaps[order, 1]
    b = np.maximum.accumulate(b)  # union of overlapping intervals
    j = np.searchsorted(a, t, side="left") - 1  # last gap starting before t
    ok = j >= 0
    out = np.zeros(t.shape, dtype=bool)
    out[ok] = t[ok] < b[j[ok]]
    return out


def segments(grid: np.ndarray, dt: float, *, factor: float = 1.5,
             d: np.ndarray | None = None) -> tuple[tuple[int, int], ...]:
    """Index ranges of ``grid`` between steps longer than ``factor * dt`` (``d``:
    ``np.diff(grid)`` if known)."""
    n = grid.shape[0]
    if n == 0:
        return ()
    d = np.diff(grid) if d is None else d
    cut = np.flatnonzero(d > factor * dt) + 1 if n > 1 and d.max() > factor * dt \
        else np.zeros(0, dtype=np.intp)
    edges = np.concatenate([[0], cut, [n]])
    return tuple((int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]))


def interp_linear(t: np.ndarray, v: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``v(t)`` at ``grid`` (held constant beyond the ends)."""
    return np.interp(grid, t, v)


def hold_previous(t: np.ndarray, v: np.ndarray, grid: np.ndarray, *,
                  tol: float = 0.0) -> np.ndarray:
    """The last value at or before each grid time (the first value before ``t[0]``).

    A sample up to ``tol`` [s] after a grid time counts as at it (timestamps written
    as decimals are a rounding error off the raster).
    """
    g = grid + tol if tol else grid
    if g.shape[0] > 4 * t.shape[0] and np.all(g[1:] >= g[:-1]):
        # a slow source on a fast raster: place the source's samples on the raster
        # (few binary searches) and count them up, the same as searching each raster
        # time among the samples (t[j] <= g[i] either way), ~5x faster
        pos = np.searchsorted(g, t, side="left")
        i = np.cumsum(np.bincount(pos, minlength=g.shape[0] + 1)[:g.shape[0]]) - 1
    else:
        i = np.searchsorted(t, g, side="right") - 1
    return v[np.clip(i, 0, v.shape[0] - 1)]


def is_uniform(t: np.ndarray, dt: float, *, gap: float, tol: float = 0.01,
               d: np.ndarray | None = None) -> bool:
    """True when every step of ``t`` is ``dt`` within ``tol * dt`` or a gap (> ``gap``)
    (``d``: ``np.diff(t)`` if known)."""
    d = np.diff(t) if d is None else d
    if d.shape[0] == 0:
        return True
    lo, hi = d.min(), d.max()  # |fl(x - dt)| is monotone on each side of dt: the
    if abs(lo - dt) <= tol * dt and abs(hi - dt) <= tol * dt:  # extremes decide
        return True
    return bool(np.all((np.abs(d - dt) <= tol * dt) | (d > gap)))
