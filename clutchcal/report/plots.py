"""The report's figures (matplotlib, Agg backend; the only matplotlib import of clutchcal).

Every function returns a :class:`matplotlib.figure.Figure` sized for an A4 page
(7.5 in wide) and leaves saving to the caller. Colours come from
:mod:`clutchcal.report.style`, one per estimator in every figure. Long logs are drawn
through a min/max envelope (:func:`envelope`), so a 1 h log at 1 kHz plots as fast as
a short one and no peak is lost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg", force=True)

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from clutchcal.events import MODES, Event, hybrid_modes, vehicle_speed  # noqa: E402
from clutchcal.params import RPM  # noqa: E402
from clutchcal.report.compute import EventStats, LogResult, ReportData  # noqa: E402
from clutchcal.report.style import (MODE_COLORS, REFERENCE_LABELS, color,  # noqa: E402
                                    short)
from clutchcal.report.style import LINESTYLES  # noqa: E402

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


#: A legend above the axes, right-aligned (the title sits on the left).
_TOP_LEGEND = {"loc": "lower right", "bbox_to_anchor": (1.0, 1.0), "borderaxespad": 0.2,
               "handlelength": 1.6, "columnspacing": 1.2}


def _figure(h: float) -> Figure:
    with matplotlib.rc_context(_RC):
        return Figure(figsize=(WIDTH, h), layout="constrained")


# -- data reduction ----------------------------------------------------------------

def envelope(t: np.ndarray, x: np.ndarray, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of ``x`` in ``bins`` equal-count bins, as a drawable line.

    Short series (fewer than ``4 * bins`` samples) are returned as they are.
    """
    n = t.size
    if n <= 4 * bins:
        return t, x
    k = n // bins
    m = k * bins
    xb = x[:m].reshape(bins, k)
    tb = t[:m].reshape(bins, k)
    with np.errstate(invalid="ignore"):
        lo = np.nanmin(xb, axis=1)
        hi = np.nanmax(xb, axis=1)
    tt = np.repeat(0.5 * (tb[:, 0] + tb[:, -1]), 2)
    xx = np.empty(2 * bins)
    xx[0::2] = lo
    xx[1::2] = hi
    if m < n:
        tt = np.append(tt, t[m:][[0, -1]])
        xx = np.append(xx, [np.nanmin(x[m:]), np.nanmax(x[m:])])
    return tt, xx


def _bands(ax, t: np.ndarray, codes: np.ndarray, colors, bins: int = 3000) -> None:
    """Shade the runs of ``codes`` (full axis height) in ``colors[code]``."""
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


def _line(ax, t, x, **kw):
    tt, xx = envelope(t, x)
    return ax.plot(tt, xx, **kw)


# -- overview (Figs 3 and 7) ------------------------------------------------------

#: The intervention flags of the overview's strip: (signal, label, colour), top down.
_FLAG_ROWS = (("brake_active", "brake", "#8c2d04"), ("abs_active", "ABS", "#d62728"),
              ("tcs_active", "TCS", "#9467bd"))


def _flag_strip(ax, t: np.ndarray, log, flags) -> None:
    """One row per flag, a bar wherever it is set (every span, however short: runs
    are taken at full resolution, then drawn at least 0.15 % of the axis wide)."""
    from clutchcal.events import runs

    n = len(flags)
    span = float(t[-1] - t[0]) if t.size > 1 else 1.0
    for i, (f, lab, col) in enumerate(flags):
        y = n - 1 - i
        rr = runs(np.asarray(log[f]) > 0.5)
        bars = [(t[a], max(t[min(b, t.size - 1)] - t[a], 0.0015 * span)) for a, b in rr]
        if bars:
            ax.broken_barh(bars, (y + 0.15, 0.7), facecolors=col, edgecolors=col, lw=0.4)
        ax.axhline(y + 0.5, color="#dddddd", lw=0.5, zorder=0)
    ax.set_yticks([n - 1 - i + 0.5 for i in range(n)], [lab for _, lab, _ in flags])
    ax.set_ylim(0, n)
    ax.grid(axis="y", visible=False)
    ax.tick_params(axis="y", length=0)
    ax.set_title("Brake / ABS / TCS active (degraded gains, $L_{ff}=0$)", fontsize=8)


def overview(r: LogResult) -> Figure:
    """Driver input, SOC, torques, speeds and gear over the whole log, with the
    torque-flow mode shaded (after the paper's Figs 3 and 7)."""
    log = r.log
    t = log.time
    modes = hybrid_modes(log, wheel_radius=r.wheel_radius)
    panels = ["pedal", "flags", "soc", "torque", "speed", "gear"]
    flags = [(f, lab, col) for f, lab, col in _FLAG_ROWS if f in log]
    have = {"pedal": "throttle" in log or "brake_pedal" in log, "soc": "soc" in log,
            "gear": "gear" in log, "torque": True, "speed": True, "flags": bool(flags)}
    panels = [p for p in panels if have[p]]
    ratios = {"pedal": 1.0, "flags": 0.18 * max(len(flags), 1), "soc": 0.8, "torque": 1.6,
              "speed": 1.6, "gear": 0.7}
    fig = _figure(1.0 + 1.45 * sum(ratios[p] for p in panels))
    with matplotlib.rc_context(_RC):
        axes = fig.subplots(len(panels), 1, sharex=True,
                            gridspec_kw={"height_ratios": [ratios[p] for p in panels]})
        axes = np.atleast_1d(axes)
        for p, ax in zip(panels, axes):
            if p != "flags":
                _bands(ax, t, modes, MODE_COLORS)
        for p, ax in zip(panels, axes):
            if p == "flags":
                _flag_strip(ax, t, log, flags)
                continue
            if p == "pedal":
                if "throttle" in log:
                    _line(ax, t, 100 * log["throttle"], color="#2b6a2b", label="accelerator")
                if "brake_pedal" in log:
                    _line(ax, t, 100 * log["brake_pedal"], color="#8c2d04", label="brake")
                ax.set_ylabel("pedal [%]")
                ax.set_ylim(-5, 105)
                ax.set_title("Driver input", fontsize=8)
            elif p == "soc":
                _line(ax, t, 100 * log["soc"], color="#333333", label="SOC")
                ax.set_ylabel("SOC [%]")
                ax.set_title("Battery", fontsize=8)
            elif p == "torque":
                if "engine_torque_nominal" in log:
                    _line(ax, t, log["engine_torque_nominal"], color="#4e79a7",
                          label="engine, nominal $T'_{e,n}$")
                if "motor_torque" in log:
                    _line(ax, t, log["motor_torque"], color="#59a14f", label="motor $T_m$")
                ref = r.estimates.reference
                if ref is not None:
                    _line(ax, t, ref, color="black", lw=0.9,
                          label="clutch $T_{ec}$, "
                          + REFERENCE_LABELS.get(r.estimates.reference_name, "reference"))
                elif r.proxy is not None:
                    _line(ax, t, r.estimates.columns[r.proxy], color=color(r.proxy), lw=0.9,
                          label=f"clutch $T_{{ec}}$, {short(r.proxy)} estimate "
                          "(no measured reference)")
                ax.set_ylabel("torque [N·m]")
                ax.set_title("Torques", fontsize=8)
            elif p == "speed":
                for name, col, lab in (("engine_speed", "#4e79a7", "engine $\\omega_e$"),
                                       ("motor_speed", "#59a14f", "motor $\\omega_m$")):
                    if name in log:
                        _line(ax, t, log[name] / RPM, color=col, label=lab)
                ax.set_ylabel("speed [rpm]")
                ax.set_title("Speeds", fontsize=8)
                v = vehicle_speed(log, wheel_radius=r.wheel_radius)
                if v is not None:
                    ax2 = ax.twinx()
                    ax2.spines["right"].set_visible(True)
                    ax2.grid(False)
                    _line(ax2, t, 3.6 * v, color="#9c755f", lw=1.0, ls="--",
                          label="vehicle (right axis)")
                    ax2.set_ylabel("vehicle speed [km/h]")
                    ax2.set_ylim(bottom=0)
                    h1, l1 = ax.get_legend_handles_labels()
                    h2, l2 = ax2.get_legend_handles_labels()
                    ax.legend(h1 + h2, l1 + l2, **_TOP_LEGEND, ncol=3)
                    continue
            elif p == "gear":
                tt, gg = t, log["gear"]
                if t.size > 4 * BINS:
                    idx = np.linspace(0, t.size - 1, 4 * BINS).astype(np.int64)
                    tt, gg = t[idx], gg[idx]
                ax.step(tt, gg, where="post", color="#333333", lw=0.9)
                ax.set_ylabel("gear [–]")
                top = int(np.nanmax(log["gear"])) if len(log) else 1
                ax.set_yticks(range(0, max(top, 1) + 1))
                ax.set_ylim(-0.4, max(top, 1) + 0.4)
                ax.grid(axis="y", visible=False)
                ax.set_title("Gear (0 = neutral)", fontsize=8)
                continue
            ax.legend(**_TOP_LEGEND, ncol=3)
        axes[-1].set_xlabel("time [s]")
        axes[-1].set_xlim(t[0], t[-1])
        present = sorted(set(np.unique(modes).tolist()))
        handles = [Patch(facecolor=MODE_COLORS[c], label=MODES[c]) for c in present
                   if MODE_COLORS[c] is not None]
        fig.legend(handles=handles, loc="outside upper center", ncol=len(handles),
                   title="torque-flow mode (shaded)", title_fontsize=7.5)
        fig.suptitle(f"Overview: {r.name}", x=0.01, ha="left", fontsize=10,
                     fontweight="bold")
    return fig


# -- event comparisons (Figs 4-6, 9-12) -------------------------------------------

#: Which estimators each kind of event figure shows (beside the reference).
EVENT_ESTIMATORS: dict[str, tuple[str, ...]] = {
    "idle_charging": ("nominal_raw", "nominal_scaled", "forward", "combined"),
    "default": ("nominal_scaled", "forward", "reverse", "combined", "kalman"),
}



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
                                       label="degraded gains of eq. (28) ($L_{ff}=0$)"))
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
            _line(ax, t, ref[sl], label=ref_label, zorder=5, **ref_kw)
        what = "RMS" if proxy is None else "RMS dev."
        for k in names:
            x = est.columns[k][sl]
            lab = short(k)
            if k in st.rms_nm:
                lag = st.lag_s.get(k, math.nan)
                lag_txt = f", lag {1e3 * lag:.0f} ms" if np.isfinite(lag) else ""
                lab += f" ({what} {st.rms_nm[k]:.1f} N·m{lag_txt})"
            fin = x[np.isfinite(x)]
            if fin.size and (fin.max() > hi or fin.min() < lo):
                off_scale.append(short(k))
            _line(ax, t, x, color=color(k), ls=LINESTYLES.get(k, "-"), label=lab,
                  zorder=4 if k == "combined" else 3)
            if ref is not None:
                _line(axe, t, x - ref[sl], color=color(k), ls=LINESTYLES.get(k, "-"), lw=0.9)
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
        ax.legend(h + extra_handles, l_ + [p.get_label() for p in extra_handles],
                  loc="lower left", bbox_to_anchor=(0, 1.0), ncol=2, fontsize=6.8)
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
    errs: dict[str, list[np.ndarray]] = {}
    for r in data.logs:
        ref = r.estimates.reference
        if ref is None:
            continue
        w = r.window
        for k in r.estimators:
            errs.setdefault(k, []).append(r.estimates.columns[k][w] - ref[w])
    e = {k: np.concatenate(v) for k, v in errs.items()}
    e = {k: v[np.isfinite(v)] for k, v in e.items() if v.size}
    if not e:
        return None
    core = [v for k, v in e.items() if k not in ("reverse", "nominal_raw") and v.size]
    m = float(np.percentile(np.abs(np.concatenate(core)), 99.0)) if core else 50.0
    m = max(m, 5.0)
    bins = np.linspace(-m, m, 61)
    keys = list(e) or ["none"]
    ncol = 4 if len(keys) > 4 else len(keys)
    nrow = int(math.ceil(len(keys) / ncol))
    fig = _figure(0.8 + 1.55 * nrow)
    with matplotlib.rc_context(_RC):
        axes = np.atleast_2d(fig.subplots(nrow, ncol, sharex=True, sharey=True,
                                          squeeze=False))
        for ax in axes.flat[len(keys):]:
            ax.set_visible(False)
        for ax, k in zip(axes.flat, keys):
            v = e.get(k, np.zeros(0))
            if v.size:
                ax.hist(np.clip(v, -m, m), bins=bins, density=True, color=color(k),
                        alpha=0.85, edgecolor="none")
                out = float(np.mean(np.abs(v) > m)) * 100
                txt = f"RMS {np.sqrt(np.mean(v * v)):.1f} N·m\nmean {np.mean(v):+.1f} N·m"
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
    from clutchcal.events import EVENT_KINDS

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


# -- calibration figures -----------------------------------------------------------

def torque_constant_figure(data: ReportData) -> Figure | None:
    """The C_i trajectory of eq. (27) in each log, with the calibrated start value and,
    on simulated logs, the true value; idle-charging windows shaded."""
    rs = [r for r in data.logs if "torque_constant" in r.estimates.columns]
    if not rs:
        return None
    rs = rs[:4]
    fig = _figure(1.2 + 1.6 * len(rs))
    with matplotlib.rc_context(_RC):
        axes = np.atleast_1d(fig.subplots(len(rs), 1, squeeze=False)[:, 0])
        for ax, r in zip(axes, rs):
            t = r.log.time
            ci = r.estimates.columns["torque_constant"]
            idle = np.zeros(t.size, dtype=np.int8)
            for e in r.events:
                if e.kind == "idle_charging":
                    idle[e.i_start:e.i_stop] = 1
            _bands(ax, t, idle, (None, MODE_COLORS[5]))
            _line(ax, t, ci, color=color("combined"), lw=1.3, label="$C_i$, eq. (27) online")
            ax.axhline(r.estimates.torque_constant, color=color("nominal_scaled"), ls="--",
                       lw=0.9, label=f"start value {r.estimates.torque_constant:.4f}")
            truth = (r.log.meta.get("truth") or {}).get("torque_constant")
            if truth is not None:
                ax.axhline(truth, color="black", ls=":", lw=1.0,
                           label=f"true value {truth:.4f} (simulator)")
            ax.set_ylabel("$C_i$ [–]")
            ax.set_xlim(t[0], t[-1])
            h, l_ = ax.get_legend_handles_labels()
            h.append(Patch(facecolor=MODE_COLORS[5], label="idle charging (learning)"))
            ax.legend(handles=h, loc="best", ncol=2, fontsize=6.8)
            ax.set_title(f"{r.name}", fontsize=8)
        axes[-1].set_xlabel("time [s]")
        fig.suptitle("Engine torque constant $C_i$ (eq. 26–27)", x=0.01, ha="left",
                     fontsize=10, fontweight="bold")
    return fig


def sensor_fit_figure(log: LogResult, fit, inertia: float, origin: str) -> Figure | None:
    """The torque sensor's inertia fit (§5.2, Fig. 8): raw torque against the tuned
    inertial torque ``J_s ω̇_e`` while the clutch is open, in time and as a scatter."""
    from clutchcal.calibration.derivative import derivative, lowpass

    lg = log.log
    if "flywheel_torque_raw" not in lg or "engine_speed" not in lg:
        return None
    windows = [w for w in getattr(fit, "windows", ()) if w.source == str(lg.source)]
    if not windows:
        return None
    t = lg.time
    cutoff = float(fit.extra.get("cutoff_hz", 10.0)) if fit is not None else 10.0
    lag = float(fit.extra.get("lag_s", 0.0)) if fit is not None else 0.0
    offset = float(fit.extra.get("offset", 0.0)) if fit is not None else 0.0
    fs = 1.0 / lg.dt
    alpha = np.empty(len(lg))
    raw_lp = np.empty(len(lg))
    for a, b in lg.segments:
        alpha[a:b] = derivative(t[a:b], lg["engine_speed"][a:b], cutoff_hz=cutoff)
        raw_lp[a:b] = lowpass(lg["flywheel_torque_raw"][a:b], fs, cutoff_hz=cutoff)
    if lag:
        alpha = np.interp(t + lag, t, alpha)
    inertial = inertia * alpha + offset
    def swing(w):
        i0 = int(np.searchsorted(t, w.start))
        i1 = int(np.searchsorted(t, w.stop, side="right"))
        seg = alpha[i0:i1]
        return float(np.ptp(seg)) if seg.size else 0.0

    best = max(windows, key=swing)
    fig = _figure(3.3)
    with matplotlib.rc_context(_RC):
        ax, axs = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.7, 1]})
        a = int(np.searchsorted(t, best.start))
        b = int(np.searchsorted(t, best.stop, side="right"))
        ax.plot(t[a:b], lg["flywheel_torque_raw"][a:b], color="#bbbbbb", lw=0.8,
                label="raw sensor torque")
        ax.plot(t[a:b], raw_lp[a:b], color="black", lw=1.3,
                label=f"raw, low-passed {cutoff:g} Hz")
        ax.plot(t[a:b], inertial[a:b], color=color("combined"), lw=1.3, ls="--",
                label="tuned inertial torque $J_s\\dot\\omega_e$")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("torque [N·m]")
        ax.legend(loc="best", fontsize=6.8)
        ax.set_title("clutch open: the window with the largest engine acceleration",
                     fontsize=8)
        xs, ys = [], []
        for w in windows:
            i0 = int(np.searchsorted(t, w.start))
            i1 = int(np.searchsorted(t, w.stop, side="right"))
            xs.append(alpha[i0:i1])
            ys.append(raw_lp[i0:i1])
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        if x.size > 20000:
            idx = np.linspace(0, x.size - 1, 20000).astype(np.int64)
            x, y = x[idx], y[idx]
        axs.scatter(x, y, s=2, color="#555555", alpha=0.35, linewidths=0, rasterized=True)
        xl = np.array([x.min(), x.max()]) if x.size else np.array([-1.0, 1.0])
        axs.plot(xl, inertia * xl + offset, color=color("combined"), lw=1.3)
        se = getattr(fit, "stderr", math.nan)
        txt = f"$J_s$ = {inertia:.4g} kg·m²"
        if fit is not None and np.isfinite(se):
            txt += f" ± {se:.1g}\n$R^2$ = {fit.r_squared:.3f}, lag {1e3 * lag:.1f} ms"
        txt += f"\n({origin})"
        axs.text(0.03, 0.97, txt, transform=axs.transAxes, va="top", fontsize=7)
        axs.set_xlabel("engine acceleration $\\dot\\omega_e$ [rad/s²]")
        axs.set_ylabel("raw torque, low-passed [N·m]")
        axs.set_title(f"all {len(windows)} clutch-open windows", fontsize=8)
        fig.suptitle(f"Torque-sensor inertia (§5.2, Fig. 8): {log.name}", x=0.01, ha="left",
                     fontsize=10, fontweight="bold")
    return fig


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
