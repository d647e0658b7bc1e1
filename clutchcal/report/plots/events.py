"""Estimator comparisons: one figure per event (the paper's Figs 4-6 and 9-12), the
error histograms and the RMS per event type."""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from clutchcal.evaluation.events import Event
from clutchcal.report.compute import EventStats, ReportData, LogResult
from clutchcal.report.plots.base import (_RC, _bands, _figure, _line, legend_columns,
                                         segments_in)
from clutchcal.report.style import LINESTYLES, REFERENCE_LABELS, color, short
from clutchcal.report.tables import lag_text


#: Which estimators each kind of event figure shows (beside the reference).
EVENT_ESTIMATORS: dict[str, tuple[str, ...]] = {
    "idle_charging": ("nominal_raw", "nominal_scaled", "forward", "combined"),
    "default": ("nominal_scaled", "forward", "reverse", "combined", "kalman"),
}
#: Drawing order and style of the event figures' traces, bottom to top: the forward
#: observer is drawn dashed and above the combined estimate, which follows it closely
#: outside the fast transients (eq. 28 is forward's slow part plus reverse's fast
#: part), so that both stay visible.
_EVENT_ZORDER = {"nominal_raw": 2.0, "nominal_scaled": 2.1, "reverse": 2.2,
                 "kalman": 2.3, "smoother": 2.3, "forward_feedforward": 2.4,
                 "combined": 3.0, "forward": 3.5}
_EVENT_STYLE = {"forward": {"ls": (0, (4, 1.6)), "lw": 1.25}, "combined": {"lw": 1.5}}


def event_window(ev: Event, t: np.ndarray, *, pad: float = 1.0) -> slice:
    """Samples from ``pad`` (at least 20 % of the event) before to after the event."""
    p = max(pad, 0.2 * ev.duration)
    a = int(np.searchsorted(t, ev.t_start - p))
    b = int(np.searchsorted(t, ev.t_end + p, side="right"))
    return slice(a, max(b, a + 2))


def _robust_limits(series: Sequence[np.ndarray]) -> tuple[float, float]:
    vals = np.concatenate([s[np.isfinite(s)] for s in series if s.size]) \
        if series else np.zeros(1)
    if vals.size == 0:
        return -1.0, 1.0
    lo, hi = float(np.min(vals)), float(np.max(vals))
    span = max(hi - lo, 10.0)
    return lo - 0.12 * span, hi + 0.12 * span


def event_figure(r: LogResult, st: EventStats) -> Figure:
    """Estimated clutch torques around one event, and their errors.

    On a log without a reference torque (``st.reference`` names a stand-in estimator,
    see :data:`clutchcal.report.compute.PROXY_REFERENCES`) the estimators are drawn
    against that estimate instead, and the figure says so: the lower panel is then
    the deviation from it, not an error.
    """
    ev = st.event
    log, est = r.log, r.estimates
    sl = event_window(ev, log.time)
    t = log.time[sl]
    segs = segments_in(log.segments, sl)
    proxy = st.reference
    ref = est.reference if proxy is None else est.columns[proxy]
    chosen = EVENT_ESTIMATORS.get(ev.kind, EVENT_ESTIMATORS["default"])
    names = [k for k in chosen if k in est.columns and k != proxy]
    fig = _figure(4.4)
    with matplotlib.rc_context(_RC):
        ax, axe = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
        degraded = r.degraded[sl] if r.degraded is not None else None
        extra_handles = []
        if degraded is not None and degraded.any():
            for a_ in (ax, axe):
                _bands(a_, t, degraded.astype(np.int8), (None, "#ececec"))
            extra_handles.append(Patch(facecolor="#ececec",
                                       label="wheel side left out (degraded, shift, slip, bound)"))
        for a_ in (ax, axe):
            a_.axvspan(ev.t_start, ev.t_end, facecolor="none", edgecolor="#888888",
                       lw=0.6, ls=(0, (2, 2)), zorder=0.5)
        inset_series = []
        if ref is not None:
            inset_series.append(ref[sl])
        off_scale = []
        for k in names:
            x = est.columns[k][sl]
            if k != "reverse" and k != "nominal_raw":
                inset_series.append(x)
        lo, hi = _robust_limits(inset_series)
        if ref is not None:
            if proxy is None:
                ref_label = REFERENCE_LABELS.get(est.reference_name, "reference")
                ref_kw = {"color": "black", "lw": 1.6}
            else:
                ref_label = f"{short(proxy)}: stand-in reference (no measured reference)"
                ref_kw = {"color": color(proxy), "lw": 2.4, "alpha": 0.75}
            _line(ax, t, ref[sl], label=ref_label, zorder=5, segments=segs, **ref_kw)
        what = "RMS" if proxy is None else "RMS dev."
        for k in names:
            x = est.columns[k][sl]
            lab = short(k)
            if k in st.rms_nm:
                lag = st.lag_s.get(k, math.nan)
                lag_txt = f", {lag_text(lag)} ms" if np.isfinite(lag) else ""
                lab += f": {st.rms_nm[k]:.1f} N·m{lag_txt}"
            fin = x[np.isfinite(x)]
            if fin.size and (fin.max() > hi or fin.min() < lo):
                off_scale.append(short(k))
            style = {"ls": LINESTYLES.get(k, "-"), **_EVENT_STYLE.get(k, {})}
            z = _EVENT_ZORDER.get(k, 2.5)
            _line(ax, t, x, color=color(k), label=lab, zorder=z, segments=segs, **style)
            band = (getattr(est, "bands", None) or {}).get(k)
            if band is not None:        # its ±2σ band (evaluation.coverage)
                b = np.asarray(band[sl])
                ax.fill_between(t, x - 2 * b, x + 2 * b, color=color(k), alpha=0.15,
                                lw=0, zorder=z - 0.1)
            if ref is not None:
                _line(axe, t, x - ref[sl], color=color(k), zorder=z, segments=segs,
                      **{**style, "lw": 0.9 if k != "forward" else 1.0})
        ax.set_ylim(lo, hi)
        ax.set_ylabel("engine clutch torque [N·m]")
        axe.axhline(0, color="black" if proxy is None else color(proxy), lw=0.6)
        axe.set_ylabel("error [N·m]" if proxy is None
                       else f"deviation from\n{short(proxy)} [N·m]")
        axe.set_xlabel("time [s]")
        axe.set_xlim(t[0], t[-1])
        if ref is not None:
            errs = [est.columns[k][sl] - ref[sl] for k in names
                    if k not in ("reverse", "nominal_raw")]
            elo, ehi = _robust_limits(errs)
            m = max(abs(elo), abs(ehi))
            axe.set_ylim(-m, m)
        if proxy is not None:
            ax.text(0.005, 0.98, f"NO MEASURED REFERENCE: compared with the {short(proxy)}"
                    " estimate;\nRMS and lag are deviations from it, not errors",
                    transform=ax.transAxes, ha="left", va="top", fontsize=6.8,
                    color="#8a4b00", zorder=6,
                    bbox={"boxstyle": "round,pad=0.3", "facecolor": "#fff8e1",
                          "edgecolor": "#f0c040", "lw": 0.6})
        h, l_ = ax.get_legend_handles_labels()
        h, l_ = h + extra_handles, l_ + [p.get_label() for p in extra_handles]
        ax.legend(h, l_, loc="lower left", bbox_to_anchor=(0, 1.0), borderaxespad=0.1,
                  ncol=legend_columns(l_), fontsize=6.4, handlelength=1.5, handletextpad=0.4,
                  columnspacing=0.9, labelspacing=0.2,
                  title=f"{what} {'error' if proxy is None else ''} over the event "
                  "[N·m], lag [ms]".replace("  ", " "), title_fontsize=6.4,
                  alignment="left")
        if off_scale:
            ax.text(0.995, 0.02, "off scale: " + ", ".join(off_scale), transform=ax.transAxes,
                    ha="right", va="bottom", fontsize=6.5, color="#555555")
        where = f"{ev.t_start:.1f}–{ev.t_end:.1f} s (dashed box)"
        title = f"{ev.label}: {r.name}, {where}"
        if proxy is not None:
            tail = f"no measured reference (vs {short(proxy)})"
            title += ("\n" if len(title) + len(tail) > 88 else " · ") + tail
        fig.suptitle(title, x=0.01, ha="left", fontsize=9, fontweight="bold")
    return fig


# -- error histograms ------------------------------------------------------------

def error_histograms(data: ReportData) -> Figure | None:
    """Distribution of the error of each estimator over the evaluation window (all
    logs pooled), one small panel per estimator on a common axis."""
    from clutchcal.report.compute import error_distribution

    dist = error_distribution(data.logs)   # counts, streamed over the logs
    if dist is None:
        return None
    m, bins = dist.limit, dist.bins
    keys = list(dist.counts)
    ncol = 4 if len(keys) > 4 else len(keys)
    nrow = int(math.ceil(len(keys) / ncol))
    fig = _figure(0.8 + 1.55 * nrow)
    with matplotlib.rc_context(_RC):
        axes = np.atleast_2d(fig.subplots(nrow, ncol, sharex=True, sharey=True,
                                          squeeze=False))
        for ax in axes.flat[len(keys):]:
            ax.set_visible(False)
        for ax, k in zip(axes.flat, keys):
            if dist.samples[k]:
                ax.hist(bins[:-1], bins=bins, weights=dist.counts[k], density=True,
                        color=color(k), alpha=0.85, edgecolor="none")
                out = dist.beyond[k] / dist.samples[k] * 100
                txt = f"RMS {dist.rms(k):.1f} N·m\nmean {dist.mean(k):+.1f} N·m"
                if out >= 0.05:
                    txt += f"\n{out:.1f} % beyond ±{m:.0f}"
                ax.text(0.98, 0.95, txt, transform=ax.transAxes, ha="right", va="top",
                        fontsize=6.5)
            ax.axvline(0, color="black", lw=0.6)
            ax.set_title(short(k), fontsize=7.5)
            ax.set_xlim(-m, m)
        for ax in axes[-1, :]:
            ax.set_xlabel("error [N·m]")
        for ax in axes[:, 0]:
            ax.set_ylabel("density [1/(N·m)]")
        fig.suptitle("Error distribution (estimate − reference), evaluation window, "
                     "all logs", x=0.01, ha="left", fontsize=10, fontweight="bold")
    return fig


def rms_by_event(data: ReportData) -> Figure | None:
    """Grouped bars: RMS error of each estimator per event type (all logs)."""
    kinds = [k for k, d in data.by_kind.items() if d["rms_nm"]]
    if not kinds:
        return None
    from clutchcal.evaluation.events import EVENT_KINDS

    names = [k for k in data.estimators if k != "nominal_raw"]
    fig = _figure(3.4)
    with matplotlib.rc_context(_RC):
        ax = fig.subplots()
        n = len(names)
        w = 0.8 / max(n, 1)
        x = np.arange(len(kinds))
        top = 0.0
        vals_all = []
        for i, k in enumerate(names):
            vals = np.array([data.by_kind[c]["rms_nm"].get(k, np.nan) for c in kinds])
            vals_all.append(vals)
            ax.bar(x - 0.4 + (i + 0.5) * w, vals, w * 0.92, color=color(k), label=short(k))
        core = np.concatenate([v for k, v in zip(names, vals_all) if k != "reverse"])
        core = core[np.isfinite(core)]
        top = float(np.max(core)) * 1.35 if core.size else 1.0
        for i, (k, vals) in enumerate(zip(names, vals_all)):
            for j, v in enumerate(vals):
                if np.isfinite(v) and v > top:
                    ax.text(x[j] - 0.4 + (i + 0.5) * w, top * 0.98, f"{v:.0f}", rotation=90,
                            ha="center", va="top", fontsize=6, color="white")
        ax.set_ylim(0, top)
        import textwrap

        ax.set_xticks(x, ["\n".join(textwrap.wrap(EVENT_KINDS[c], 15)) for c in kinds],
                      fontsize=6.8)
        ax.grid(axis="x", visible=False)
        ax.set_ylabel("RMS error [N·m]")
        ax.legend(ncol=min(n, 4), loc="lower left", bbox_to_anchor=(0, 1.0), fontsize=6.8)
        fig.suptitle("RMS error per event type, all logs (bars cut at the top are labelled)",
                     x=0.01, ha="left", fontsize=10, fontweight="bold")
    return fig

