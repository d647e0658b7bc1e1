"""The overview of a whole drive: driver input, flags, SOC, torques, speeds and gear,
with the torque-flow mode shaded (after the paper's Figs 3 and 7)."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from clutchcal.evaluation.events import MODES, hybrid_modes, vehicle_speed
from clutchcal.params import RPM
from clutchcal.report.compute import PROXY_REFERENCES, LogResult
from clutchcal.report.plots.base import _RC, _TOP_LEGEND, BINS, _bands, _figure, _line
from clutchcal.report.style import MODE_COLORS, REFERENCE_LABELS, color, short


#: The intervention flags of the overview's strip: (signal, label, colour), top down.
_FLAG_ROWS = (("brake_active", "brake", "#8c2d04"), ("abs_active", "ABS", "#d62728"),
              ("tcs_active", "TCS", "#9467bd"))


def _flag_strip(ax, t: np.ndarray, log, flags) -> None:
    """One row per flag, a bar wherever it is set (every span, however short: runs
    are taken at full resolution, then drawn at least 0.15 % of the axis wide)."""
    from clutchcal.evaluation.events import run_array as runs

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


#: Points of an overview band per segment at most: a 1 h log at 1 kHz stays light.
BAND_POINTS = 2000


def band_envelope(t, x, sigma, segments):
    """``(t, lower, upper)`` per segment of the ±2σ band of ``x``, decimated to at most
    :data:`BAND_POINTS` bins per segment, each bin's lowest lower and highest upper
    edge (so no excursion of the band is lost)."""
    x, sigma = np.asarray(x, dtype=np.float64), np.asarray(sigma, dtype=np.float64)
    lo, hi = x - 2 * sigma, x + 2 * sigma
    out = []
    for a, b in segments or ((0, len(t)),):
        if b - a < 2:
            continue
        step = max(1, -(-(b - a) // BAND_POINTS))
        starts = np.arange(a, b, step)
        with np.errstate(invalid="ignore"):
            out.append((t[starts], np.fmin.reduceat(lo[a:b], starts - a),
                        np.fmax.reduceat(hi[a:b], starts - a)))
    return out


#: The engine's traces (nominal torque, speed): apart from every estimator's colour.
ENGINE_COLOR = "#8c6d31"


def overview(r: LogResult) -> Figure:
    """Driver input, SOC, torques, speeds and gear over the whole log, with the
    torque-flow mode shaded (after the paper's Figs 3 and 7)."""
    log = r.log
    t = log.time
    segs = log.segments
    modes = hybrid_modes(log, params=r.vehicle)
    engine_only = "motor_torque" not in log

    def line(ax, t, x, **kw):   # every trace breaks at the gaps between segments
        return _line(ax, t, x, segments=segs, **kw)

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
                _bands(ax, t, modes, MODE_COLORS, segments=segs)
        for p, ax in zip(panels, axes):
            if p == "flags":
                _flag_strip(ax, t, log, flags)
                continue
            if p == "pedal":
                if "throttle" in log:
                    line(ax, t, 100 * log["throttle"], color="#2b6a2b",
                         label="accelerator")
                if "brake_pedal" in log:
                    line(ax, t, 100 * log["brake_pedal"], color="#8c2d04", label="brake")
                ax.set_ylabel("pedal [%]")
                ax.set_ylim(-5, 105)
                ax.set_title("Driver input", fontsize=8)
            elif p == "soc":
                line(ax, t, 100 * log["soc"], color="#333333", label="SOC")
                ax.set_ylabel("SOC [%]")
                ax.set_title("Battery", fontsize=8)
            elif p == "torque":
                if "engine_torque_nominal" in log:
                    line(ax, t, log["engine_torque_nominal"], color=ENGINE_COLOR,
                          label="engine, nominal $T'_{e,n}$")
                if "motor_torque" in log:
                    line(ax, t, log["motor_torque"], color="#59a14f",
                         label="motor $T_m$")
                ref = r.estimates.reference
                est = r.estimates.columns
                # the best estimate the log has where nothing measured the clutch
                # torque: the stand-in of the event figures, else the forward observer
                # (an engine-only log runs only the engine side)
                best = r.proxy or next((k for k in (*PROXY_REFERENCES, "forward")
                                        if k in est), None)
                if ref is not None:
                    line(ax, t, ref, color="black", lw=0.9,
                          label="clutch $T_{ec}$, "
                          + REFERENCE_LABELS.get(r.estimates.reference_name, "reference"))
                elif best is not None:
                    line(ax, t, est[best], color=color(best), lw=1.0,
                          zorder=3, label=f"clutch $T_{{ec}}$, {short(best)} estimate "
                          "(no measured reference)")
                bands = getattr(r.estimates, "bands", None) or {}
                for k in (k for k in bands if k in est):   # each with its ±2σ band
                    if ref is not None or k != best:
                        line(ax, t, est[k], color=color(k), lw=0.8, zorder=2.5,
                             label=f"{short(k)} estimate")
                    for tt, lo, hi in band_envelope(t, est[k], bands[k], segs):
                        ax.fill_between(tt, lo, hi, color=color(k), alpha=0.15, lw=0,
                                        zorder=2)
                    ax.fill_between([], [], [], color=color(k), alpha=0.15, lw=0,
                                    label=f"{short(k)} ±2σ")
                ax.set_ylabel("torque [N·m]")
                ax.set_title("Torques", fontsize=8)
            elif p == "speed":
                for name, col, lab in (("engine_speed", ENGINE_COLOR, "engine $\\omega_e$"),
                                       ("motor_speed", "#59a14f", "motor $\\omega_m$")):
                    if name in log:
                        line(ax, t, log[name] / RPM, color=col, label=lab)
                ax.set_ylabel("speed [rpm]")
                ax.set_title("Speeds", fontsize=8)
                v = vehicle_speed(log, wheel_radius=r.vehicle.vehicle.wheel_radius)
                if v is not None:
                    ax2 = ax.twinx()
                    ax2.spines["right"].set_visible(True)
                    ax2.grid(False)
                    line(ax2, t, 3.6 * v, color="#9c755f", lw=1.0, ls="--",
                          label="vehicle (right axis)")
                    ax2.set_ylabel("vehicle speed [km/h]")
                    ax2.set_ylim(bottom=0)
                    h1, l1 = ax.get_legend_handles_labels()
                    h2, l2 = ax2.get_legend_handles_labels()
                    ax.legend(h1 + h2, l1 + l2, **_TOP_LEGEND, ncol=3)
                    continue
            elif p == "gear":
                for a, b in segs:   # one step line per segment: none across a gap
                    tt, gg = t[a:b], log["gear"][a:b]
                    m = max(2, int(4 * BINS * (b - a) / max(t.size, 1)))
                    if tt.size > m:
                        idx = np.linspace(0, tt.size - 1, m).astype(np.int64)
                        tt, gg = tt[idx], gg[idx]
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
        title = "torque-flow mode (shaded)" + (
            "; no motor signals: engine side only" if engine_only else "")
        fig.legend(handles=handles, loc="outside lower center", ncol=max(len(handles), 1),
                   title=title, title_fontsize=7.5, fontsize=6.8, handlelength=1.4,
                   columnspacing=1.0)
        fig.suptitle(f"Overview: {r.name}", x=0.01, ha="left", fontsize=10,
                     fontweight="bold")
    return fig

