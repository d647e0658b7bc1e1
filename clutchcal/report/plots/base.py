"""What every figure of the report shares: style, data reduction, bands, legends, saving.

The only module besides its siblings in :mod:`clutchcal.report.plots` that imports
matplotlib (Agg backend).
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg", force=True)

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

WIDTH = 7.5  # in, A4 text width with margins
#: Points per drawn line: envelopes are computed on this many bins.
BINS = 1500

_RC = {
    "font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7,
    "xtick.labelsize": 7.5, "ytick.labelsize": 7.5, "axes.spines.top": False,
    "axes.spines.right": False, "axes.grid": True, "grid.color": "#e6e6e6",
    "grid.linewidth": 0.6, "axes.axisbelow": True, "lines.linewidth": 1.1,
    "legend.frameon": False, "svg.fonttype": "none", "figure.dpi": 100,
    "savefig.dpi": 150, "axes.titlelocation": "left", "axes.titleweight": "bold",
    "svg.hashsalt": "clutchcal",
}

#: A compact legend above the axes, right-aligned (the title sits on the left): one
#: row where it fits, short handles, tight spacing.
_TOP_LEGEND = {"loc": "lower right", "bbox_to_anchor": (1.0, 1.0), "borderaxespad": 0.1,
               "handlelength": 1.4, "handletextpad": 0.4, "columnspacing": 1.0,
               "labelspacing": 0.25, "fontsize": 6.8}


def legend_columns(labels, *, max_chars: int = 125, most: int = 4) -> int:
    """The most legend columns (up to ``most``) whose labels fit the figure's width.

    matplotlib fills columns top to bottom, the first ``n % ncol`` of them one entry
    longer, each as wide as its longest label plus the handle (about 5 characters);
    ``max_chars`` is what the 7.5 in width holds at 6.4 pt.
    """
    n = len(labels)
    for ncol in range(min(most, max(n, 1)), 1, -1):
        rows, big = divmod(n, ncol)
        sizes = [rows + 1] * big + [rows] * (ncol - big)
        cols, a = [], 0
        for k in sizes:
            cols.append(labels[a:a + k])
            a += k
        if sum(max((len(x) for x in c), default=0) + 5 for c in cols) <= max_chars:
            return ncol
    return 1


def _figure(h: float) -> Figure:
    with matplotlib.rc_context(_RC):
        return Figure(figsize=(WIDTH, h), layout="constrained")


# -- data reduction ----------------------------------------------------------------

def _segments(n: int, segments) -> list[tuple[int, int]]:
    """``segments`` (``(start, stop)`` index pairs) clipped to ``[0, n)``, non-empty, in
    order; the whole series when None."""
    if not segments:
        return [(0, n)] if n else []
    out = [(max(0, int(s)), min(n, int(e))) for s, e in segments]
    return sorted((s, e) for s, e in out if e > s)


def envelope_bins(t: np.ndarray, x: np.ndarray, bins: int = BINS, segments=None):
    """The bins of :func:`envelope`: ``(starts, stops, lo, hi, tx)``.

    The samples are cut into ``bins`` nearly equal-count bins (the counts differ by at
    most one, so every sample is in one: none is left over), and additionally at each
    segment start, so that no bin spans a gap. ``lo``/``hi`` are each bin's NaN-ignoring
    minimum and maximum (NaN for a bin of NaNs), ``tx`` the time its stroke is drawn at:
    the first sample's time for a segment's first bin, the last sample's for its last,
    else the middle of the bin (always within the bin's own time span).
    """
    n = t.size
    segs = _segments(n, segments)
    edges = set(np.linspace(0, n, max(1, min(bins, n)) + 1).astype(np.int64).tolist())
    for s, e in segs:
        edges.update((s, e))
    edges = np.array(sorted(edges), dtype=np.int64)
    starts, stops = edges[:-1], edges[1:]
    keep = stops > starts
    starts, stops = starts[keep], stops[keep]
    with np.errstate(invalid="ignore"):
        lo = np.fmin.reduceat(x, starts)
        hi = np.fmax.reduceat(x, starts)
    tx = 0.5 * (t[starts] + t[stops - 1])
    seg_starts = np.array([s for s, _ in segs], dtype=np.int64)
    seg_stops = np.array([e for _, e in segs], dtype=np.int64)
    first = np.isin(starts, seg_starts)
    last = np.isin(stops, seg_stops)
    tx = np.where(first, t[starts], np.where(last, t[stops - 1], tx))
    return starts, stops, lo, hi, tx


def envelope(t: np.ndarray, x: np.ndarray, bins: int = BINS,
             segments=None) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of ``x`` as a drawable line, broken (NaN) between segments.

    Each bin of :func:`envelope_bins` becomes a vertical stroke from its minimum to
    its maximum at its time, so every sample lies within the drawn envelope. Short
    series (at most ``4 * bins`` samples) are drawn as they are, with a NaN point
    between segments so that no line crosses a gap.
    """
    n = t.size
    segs = _segments(n, segments)
    if n <= 4 * bins:
        if len(segs) <= 1:
            return t, x
        tt = np.concatenate([np.append(t[s:e], np.nan) for s, e in segs])[:-1]
        xx = np.concatenate([np.append(x[s:e], np.nan) for s, e in segs])[:-1]
        return tt, xx
    starts, stops, lo, hi, tx = envelope_bins(t, x, bins, segs)
    gap_after = np.isin(stops, [e for _, e in segs[:-1]])
    k = 2 + gap_after.astype(np.int64)             # points per bin: lo, hi (, NaN)
    pos = np.concatenate([[0], np.cumsum(k)[:-1]])
    tt = np.full(int(k.sum()), np.nan)
    xx = np.full(tt.size, np.nan)
    tt[pos], tt[pos + 1] = tx, tx
    xx[pos], xx[pos + 1] = lo, hi
    return tt, xx


def segments_in(segments, sl: slice) -> list[tuple[int, int]]:
    """The log's ``segments`` within the sample window ``sl``, relative to its start."""
    a, b = sl.start or 0, sl.stop
    return [(max(s, a) - a, min(e, b) - a) for s, e in segments if min(e, b) > max(s, a)]


def _bands(ax, t: np.ndarray, codes: np.ndarray, colors, bins: int = 3000,
           segments=None) -> None:
    """Shade the runs of ``codes`` (full axis height) in ``colors[code]``; with
    ``segments``, each segment apart (the gaps between them stay unshaded)."""
    segs = _segments(t.size, segments)
    if len(segs) > 1:
        for a, b in segs:
            if b - a > 1:
                _bands(ax, t[a:b], codes[a:b], colors,
                       max(2, int(bins * (b - a) / t.size)))
        return
    if t.size > 2 * bins:
        idx = np.linspace(0, t.size - 1, bins).astype(np.int64)
        t, codes = t[idx], codes[idx]
    ch = np.flatnonzero(np.diff(codes) != 0) + 1
    starts = np.concatenate([[0], ch])
    stops = np.concatenate([ch, [t.size - 1]])
    by_code: dict[int, list[tuple[float, float]]] = {}
    for a, b in zip(starts, stops):
        c = int(codes[a])
        by_code.setdefault(c, []).append((t[a], t[b] - t[a]))
    for c, spans in by_code.items():
        col = colors[c] if 0 <= c < len(colors) else None
        if col is None:
            continue
        ax.broken_barh(spans, (0, 1), transform=ax.get_xaxis_transform(),
                       facecolors=col, edgecolors="none", zorder=0)


def _line(ax, t, x, *, segments=None, **kw):
    """``x`` over ``t`` through :func:`envelope`, broken at the segment gaps."""
    tt, xx = envelope(t, x, segments=segments)
    return ax.plot(tt, xx, **kw)


def save(fig: Figure, stem, *, formats: Sequence[str] = ("png", "svg")) -> dict[str, bytes]:
    """The figure rendered in each format, as bytes (the caller writes them)."""
    import io

    out = {}
    for fmt in formats:
        buf = io.BytesIO()
        meta = {"Date": None} if fmt == "svg" else ({"Software": None} if fmt == "png" else {})
        fig.savefig(buf, format=fmt, dpi=150, metadata=meta)
        out[fmt] = buf.getvalue()
        # the layout is settled by the first rendering: keep it for the others
        fig.set_layout_engine("none")
    return out
