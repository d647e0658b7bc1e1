"""Building the report: analyse, draw, assemble, write.

:func:`build_report` returns every output file as bytes (nothing is written);
:func:`write_report` puts them in a directory, atomically and only with ``force`` over
a non-empty one.
"""

from __future__ import annotations

import datetime as _dt
import math
import platform
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from clutchcal import __version__
from clutchcal.errors import ClutchcalError, OutputExistsError
from clutchcal.events import EVENT_KINDS
from clutchcal.outputs import write_bytes_atomic
from clutchcal.params import Params
from clutchcal.report import compute, html as H, tables
from clutchcal.report.compute import ReportData
from clutchcal.report.style import label
from clutchcal.signals import Log

#: Event figures per event type (the worst by RMS of the combined estimator).
MAX_EVENT_FIGURES = 3


@dataclass(frozen=True)
class Report:
    """The report's files (name -> bytes), the analysis they show, and timings."""

    files: dict[str, bytes]
    data: ReportData
    timings: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


def _slug(s: str) -> str:
    s = re.sub(r"[^A-Za-z0-9]+", "-", s).strip("-").lower()
    return s[:40] or "log"


def _rank_key(st) -> float:
    for k in ("combined", "forward", "nominal_scaled"):
        if k in st.rms_nm:
            return st.rms_nm[k]
    return max(st.rms_nm.values()) if st.rms_nm else -1.0


def select_events(data: ReportData, per_kind: int = MAX_EVENT_FIGURES) -> list[tuple[Any, Any]]:
    """``(log result, event stats)`` to draw: per kind the worst ``per_kind`` evaluated
    events over the logs with a reference torque, by RMS error of the combined
    estimator, and as many again over the logs without one, by the combined
    estimator's deviation from the stand-in reference (:attr:`LogResult.proxy`);
    in kind order, then log and time."""
    out = []
    for kind in EVENT_KINDS:
        chosen = []
        for proxy in (False, True):
            cands = [(r, s) for r in data.logs
                     for s in (r.proxy_stats if proxy else r.event_stats)
                     if s.event.kind == kind and s.evaluated]
            cands.sort(key=lambda rs: -_rank_key(rs[1]))
            chosen += cands[:per_kind]
        chosen.sort(key=lambda rs: (data.logs.index(rs[0]), rs[1].event.t_start))
        out += chosen
    return out


def _input_records(logs: Sequence[Log]) -> list[dict[str, Any]]:
    from clutchcal.calibration.provenance import input_record

    return [input_record(lg) for lg in logs]


def _sensor_fit(data: ReportData, notes: list[str]):
    """The J_s fit over the logs with a flywheel sensor: ``(fit, inertia, origin)``."""
    logs = [r.log for r in data.logs if "flywheel_torque_raw" in r.log]
    if not logs:
        return None, None, None
    from clutchcal.calibration.sensor import fit_sensor_inertia

    try:
        fit = fit_sensor_inertia(logs)
    except ClutchcalError as e:
        notes.append(f"sensor-inertia figure left out: {e.what}")
        return None, None, None
    cal = data.calibration
    if cal is not None and getattr(cal, "sensor_inertia", None) is not None:
        return fit, float(cal.sensor_inertia), "value from the calibration file"
    if not fit.success:
        notes.append(f"sensor-inertia fit did not succeed: {fit.message}")
    return fit, float(fit.value), "fitted on these logs"


def build_report(logs: Sequence[Log], params: Params, calibration=None, *,
                 inputs: dict[str, str | None] | None = None, command: str = "",
                 max_event_figures: int = MAX_EVENT_FIGURES,
                 formats: Sequence[str] = ("png", "svg"), kalman: bool | None = None,
                 progress: Callable[[str], None] | None = None) -> Report:
    """Analyse ``logs`` and render every output of ``clutchcal report``.

    Parameters
    ----------
    logs : the logs (canonical signals)
    params : the vehicle model
    calibration : a :class:`~clutchcal.calibration.Calibration`, or None
    inputs : the parameter, calibration, channel-map and DBC files given, by
        ``"params"``, ``"calibration"``, ``"map"``, ``"dbc"`` (``"dbc 1"``, ...), each with
        its ``"<key>_sha256"`` (for provenance; see ``cli.common.input_files``)
    command : the command line, for provenance
    max_event_figures : event figures per event type
    formats : vector/raster formats written for each figure besides the embedded PNG
    kalman : include the Kalman filter and RTS smoother (None: for logs up to
        :data:`clutchcal.report._api.KALMAN_AUTO_LIMIT` samples)
    progress : called with a line of text at each step (e.g. printing to a terminal)
    """
    from clutchcal.report import plots

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    data = compute.analyse(logs, params, calibration, kalman=kalman, progress=progress)
    timings["analysis"] = time.perf_counter() - t0
    notes: list[str] = list(data.notes)
    files: dict[str, bytes] = {}
    records = _input_records(logs)

    files["rms.json"] = tables.rms_json(data, records).encode()
    files["rms.csv"] = tables.rms_csv(data).encode()
    files["events.csv"] = tables.events_csv(data).encode()
    files["rms.md"] = tables.rms_md(data).encode()

    figs: list[tuple[str, str, str, Any]] = []  # (section, stem, caption, builder)
    multi = len(data.logs) > 1
    for i, r in enumerate(data.logs):
        stem = "overview" + (f"-{i + 1:02d}-{_slug(r.name)}" if multi else "")
        figs.append(("overview", stem,
                     f"Overview of {r.name}: driver input, SOC, torques, speeds and gear; "
                     "background: torque-flow mode (cf. the paper's Figs 3 and 7).",
                     lambda r=r: plots.overview(r)))
    figs.append(("events", "rms-by-event",
                 "RMS error per event type over all logs (see the tables above).",
                 lambda: plots.rms_by_event(data)))
    sel = select_events(data, max_event_figures)
    counts: dict[str, int] = {}
    for r, st in sel:
        kind = st.event.kind
        counts[kind] = counts.get(kind, 0) + 1
        stem = f"event-{kind.replace('_', '-')}-{counts[kind]}" + \
            (f"-{data.logs.index(r) + 1:02d}" if multi else "")
        if st.reference is None:
            cap = (f"{st.event.label} in {r.name}, {st.event.t_start:.2f}–"
                   f"{st.event.t_end:.2f} s: estimated clutch torques (top) and their "
                   "errors (bottom); legend gives the RMS error and lag of each estimator "
                   "over the event.")
        else:
            stem += "-noref"
            cap = (f"No measured reference: {st.event.label} in {r.name}, "
                   f"{st.event.t_start:.2f}–{st.event.t_end:.2f} s. This log has no "
                   "reference torque, so the estimators are compared with the "
                   f"{label(st.reference)} estimate, the best reconstruction available: "
                   "estimates (top), their deviation from it (bottom); legend gives the "
                   "RMS deviation and lag over the event. Deviations are not errors.")
        figs.append((f"ev:{kind}", stem, cap, lambda r=r, st=st: plots.event_figure(r, st)))
    figs.append(("errors", "error-histograms",
                 "Distribution of the estimation error over the evaluation window, one panel "
                 "per estimator on a common axis (errors beyond the axis are drawn at its "
                 "edge).",
                 lambda: plots.error_histograms(data)))
    fit, inertia, origin = _sensor_fit(data, notes)
    if fit is not None:
        r0 = next(r for r in data.logs if "flywheel_torque_raw" in r.log
                  and any(w.source == str(r.log.source) for w in fit.windows))
        figs.append(("calibration", "sensor-inertia",
                     "Torque-sensor inertia (§5.2, cf. Fig. 8): while the engine clutch is "
                     "open the calibrated sensor must read zero, so the raw sensor torque "
                     "must equal the inertial torque J_s·dω_e/dt.",
                     lambda: plots.sensor_fit_figure(r0, fit, inertia, origin)))
    figs.append(("calibration", "torque-constant",
                 "Engine torque constant C_i learnt by eq. (27) during idle charging.",
                 lambda: plots.torque_constant_figure(data)))
    from clutchcal.report import plots_ident    # drive shaft, J_v, wheel-speed timing
    figs += [("calibration", stem, cap, fn) for stem, cap, fn in
             plots_ident.identification_figures([r.log for r in data.logs], data.params)]

    rendered: list[tuple[str, str, str, bytes]] = []
    t1 = time.perf_counter()
    fmts = tuple(dict.fromkeys(("png", *formats)))
    for j, (section, stem, cap, out) in enumerate(_render_all(figs, fmts, progress)):
        if out is None:
            continue
        for fmt, b in out.items():
            files[f"figures/{stem}.{fmt}"] = b
        rendered.append((section, stem, cap, out["png"]))
    timings["figures"] = time.perf_counter() - t1

    files["index.html"] = _page(data, rendered, records, inputs or {}, command, notes,
                                formats).encode()
    timings["total"] = time.perf_counter() - t0
    return Report(files, data, timings, tuple(notes))


#: The figures being rendered, for forked workers (they inherit it, nothing is pickled
#: but the figure index and the rendered bytes).
_FIGS: list = []
_FMTS: tuple = ()


def _render_one(j: int):
    from clutchcal.report import plots

    fig = _FIGS[j][3]()
    return None if fig is None else plots.save(fig, _FIGS[j][1], formats=_FMTS)


def _workers(n_figs: int) -> int:
    import multiprocessing
    import os

    if n_figs < 4 or "fork" not in multiprocessing.get_all_start_methods():
        return 1
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, 4))


def _render_all(figs, fmts, progress):
    """Render every figure, in forked worker processes when there are several CPUs
    (matplotlib is single-threaded); yields ``(section, stem, caption, bytes|None)``
    in order."""
    global _FIGS, _FMTS
    _FIGS, _FMTS = figs, fmts
    n = _workers(len(figs))
    try:
        if n > 1:
            import multiprocessing

            with multiprocessing.get_context("fork").Pool(n) as pool:
                for j, out in enumerate(pool.imap(_render_one, range(len(figs)))):
                    if progress:
                        progress(f"figure {j + 1}/{len(figs)}: {figs[j][1]}")
                    yield (*figs[j][:3], out)
            return
        for j in range(len(figs)):
            if progress:
                progress(f"figure {j + 1}/{len(figs)}: {figs[j][1]}")
            yield (*figs[j][:3], _render_one(j))
    finally:
        _FIGS, _FMTS = [], ()


def _fmt_dur(s: float) -> str:
    return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min"


def _page(data: ReportData, rendered, records, inputs, command, notes, formats) -> str:
    E = H.esc
    ov = data.overall
    multi = len(data.logs) > 1
    fig_files = lambda stem: ", ".join(f"figures/{stem}.{f}"  # noqa: E731
                                       for f in dict.fromkeys(("png", *formats)))
    figs_in = lambda sec: [x for x in rendered if x[0] == sec]  # noqa: E731
    sections = []

    # summary
    total = sum(r.log.duration for r in data.logs)
    noref = [r for r in data.logs if not r.metrics.rms_nm]
    if ov["rms_nm"]:
        s = [f"<p>{len(data.logs)} log{'s' if multi else ''}, {_fmt_dur(total)} in all. "
             f"Table in the layout of the paper's Tables 4 and 5"
             f"{', over all logs' if multi else ''}"
             f"{' with a reference torque' if noref else ''}:</p>", H.paper_table(ov)]
    else:
        s = [f"<p>{len(data.logs)} log{'s' if multi else ''}, {_fmt_dur(total)} in all.</p>"]
    if noref:
        proxies = sorted({label(r.proxy) for r in noref if r.proxy})
        s.append('<div class="note"><b>No measured reference</b> in '
                 + E(", ".join(r.name for r in noref))
                 + ": neither a flywheel torque sensor (<code>flywheel_torque_raw</code>) "
                 "nor ground truth (<code>clutch_torque_true</code>), so there are no RMS "
                 "errors for " + ("these logs" if len(noref) > 1 else "this log") + "."
                 + (" Their event figures compare the estimators with the "
                    + E(" / ".join(proxies)) + " estimate instead, the best reconstruction "
                    "available: deviations from it, not errors." if proxies else "")
                 + "</div>")
    for n in notes:
        if noref and any(n in r.notes and ("no reference torque" in n
                                           or "event figures compare" in n)
                         for r in noref):
            continue  # said once, above
        s.append(f'<div class="note">{E(n)}</div>')
    sections.append(("summary", "Summary", "\n".join(s)))

    # inputs
    rows = []
    for r, rec in zip(data.logs, records):
        lg = r.log
        rate = f"{1 / lg.dt:.0f} Hz" if len(lg) > 1 else ""
        rows.append(f"<tr><td>{E(r.name)}</td><td>{E(lg.source)}</td>"
                    f"<td>{E(rec.get('format', lg.meta.get('format', '')))}</td>"
                    f'<td class="n">{len(lg)}</td><td class="n">{lg.duration:.1f}</td>'
                    f'<td class="n">{rate}</td><td class="n">{len(lg.segments)}</td>'
                    f"<td class=\"hash\">{E(rec.get('sha256', ''))}"
                    f"{' (of the signals)' if rec.get('hashed') == 'signals' else ''}</td></tr>")
    s = ['<h3>Logs</h3><table><tr><th>log</th><th>source</th><th>format</th>'
         '<th class="n">samples</th><th class="n">duration [s]</th><th class="n">rate</th>'
         '<th class="n">segments</th><th>SHA-256</th></tr>' + "".join(rows) + "</table>"]
    p = data.params
    s.append(f"<h3>Parameters</h3><p>From: {E(p.source)}"
             + (f" (<span class=\"hash\">{E(inputs['params_sha256'])}</span>)"
                if inputs.get("params_sha256") else "") + "</p>")
    ptab = []
    for tab, vals in p.to_dict().items():
        for k, v in vals.items():
            ptab.append((f"[{tab}] {k}", ", ".join(f"{x:g}" for x in v)
                         if isinstance(v, list) else f"{v:g}"))
    s.append(f"<details><summary>all {len(ptab)} parameters</summary>"
             f"{H.kv_table(ptab)}</details>")
    cal = data.calibration
    s.append("<h3>Calibration</h3>")
    if cal is None:
        c0 = {r.estimates.torque_constant_source for r in data.logs}
        s.append("<p>No calibration file given. C_i for the scaled nominal torque: "
                 + E("; ".join(sorted(c0))) + ".</p>")
    else:
        s.append(f"<p>From: {E(inputs.get('calibration') or 'calibration given')}"
                 + (f" (<span class=\"hash\">{E(inputs['calibration_sha256'])}</span>)"
                    if inputs.get("calibration_sha256") else "") + "</p>")
        crow = []
        if cal.sensor_inertia is not None:
            crow.append(("[sensor] inertia J_s", f"{cal.sensor_inertia:.5g} kg·m²"
                         + (f" ± {cal.sensor_inertia_stderr:.2g}"
                            if cal.sensor_inertia_stderr else "")))
        if cal.torque_constant is not None:
            crow.append(("[engine] torque_constant C_i", f"{cal.torque_constant:.4f}"
                         + (f" ± {cal.torque_constant_stderr:.2g}"
                            if cal.torque_constant_stderr else "")))
        for k, v in cal.observer.items():
            se = cal.observer_stderr.get(k)
            crow.append((f"[observer] {k}", f"{v:.5g}" + (f" ± {se:.2g}" if se else "")))
        s.append(H.kv_table(crow) if crow else "<p>(empty)</p>")
    if inputs.get("map"):
        s.append(f"<h3>Channel map</h3><p>{E(inputs['map'])}"
                 + (f" (<span class=\"hash\">{E(inputs['map_sha256'])}</span>)"
                    if inputs.get("map_sha256") else "") + "</p>")
    sections.append(("inputs", "Inputs", "\n".join(s)))

    # tables
    s = []
    if multi:
        for r in data.logs:
            s.append(f"<h3>{E(r.name)}</h3>")
            if not r.metrics.rms_nm:
                s.append('<p class="sub">No reference torque in this log: no RMS '
                         "errors.</p>")
                continue
            s.append(H.paper_table(r.metrics.to_dict()))
            if any(d["evaluated"] for d in r.by_kind.values()):
                s.append(f"<h4>{E(r.name)}: RMS error per event type (N·m)</h4>"
                         + H.kind_table(data, "rms_nm", ".2f", by_kind=r.by_kind))
        sections.append(("per-log", "RMS per log", "\n".join(s)))
        s = []
    if data.by_kind and not any(d["evaluated"] for d in data.by_kind.values()):
        s.append("<p>Events were detected (listed below), but no log has a reference "
                 "torque, so there is no RMS error per event type. See the estimator "
                 "comparisons per event further down (against a stand-in reference).</p>")
    elif data.by_kind:
        s.append("<p>Events are detected from the signals (no scenario script). Each is "
                 "evaluated on the samples of the overall window that fall inside it "
                 "(events with the clutch open throughout are counted but not evaluated: "
                 "the column heading gives evaluated/detected). RMS is pooled over the "
                 "events of a type, the peak error is the largest, the lag is the median "
                 "of the per-event lags from the peak of the cross-correlation with the "
                 "reference (±0.5 s; positive: the estimate is late). Bold: best in the "
                 "column.</p>")
        never = [EVENT_KINDS[k] for k, d in data.by_kind.items() if not d["evaluated"]]
        if never:
            s.append(f"<p class=\"sub\">Detected but never evaluated (clutch open "
                     f"throughout{', or only in logs without a reference' if noref else ''}): "
                     f"{E(', '.join(never))}.</p>")
        per = " per log in “RMS per log” above" if multi else ""
        s.append(f"<h3>RMS error (N·m){', all logs' if multi else ''}</h3>"
                 + (f'<p class="sub">Pooled over all logs; the same table{per}.</p>'
                    if multi else "")
                 + H.kind_table(data, "rms_nm", ".2f"))
        s.append("<h3>% improved relative to the scaled nominal torque</h3>"
                 + H.kind_table(data, "improvement_pct", ".1f").replace("<b>", "")
                 .replace("</b>", ""))
        s.append("<h3>Peak error (N·m)</h3>" + H.kind_table(data, "peak_error_nm", ".1f"))
        s.append("<h3>Lag (ms)</h3>" + H.kind_table(data, "lag_s", ".0f", 1e3))
        for sec, stem, cap, png in figs_in("events"):
            s.append(H.figure_html(png, cap, fig_files(stem)))
    if data.by_kind:
        ev_rows = []
        for r in data.logs:
            for st in r.event_stats:
                e = st.event
                c = st.rms_nm.get("combined")
                ev_rows.append(
                    f"<tr><td>{E(r.name)}</td><td>{E(e.label)}</td>"
                    f'<td class="n">{e.t_start:.2f}</td><td class="n">{e.t_end:.2f}</td>'
                    f'<td class="n">{st.samples}</td>'
                    f'<td class="n">{H._n(c, ".2f") if c is not None else "–"}</td>'
                    f'<td class="n">{H._n(st.peak_error_nm.get("combined"), ".1f")}</td>'
                    f'<td class="n">{H._n(1e3 * st.lag_s.get("combined", math.nan), ".0f")}'
                    "</td></tr>")
        s.append(f"<details><summary>all {len(ev_rows)} detected events (combined "
                 "estimator; every estimator in events.csv and rms.json)</summary>"
                 "<table><tr><th>log</th><th>event</th><th class=\"n\">start [s]</th>"
                 "<th class=\"n\">end [s]</th><th class=\"n\">samples in window</th>"
                 "<th class=\"n\">RMS [N·m]</th><th class=\"n\">peak [N·m]</th>"
                 "<th class=\"n\">lag [ms]</th></tr>" + "".join(ev_rows)
                 + "</table></details>")
    sections.append(("events", "RMS per event type", "\n".join(s)))

    # figures
    s = [H.figure_html(png, cap, fig_files(stem)) for _, stem, cap, png in figs_in("overview")]
    sections.append(("overview", "Overview" + ("s" if multi else ""), "\n".join(s)))
    s = []
    for kind, lab in EVENT_KINDS.items():
        fs = figs_in(f"ev:{kind}")
        if not fs:
            continue
        n_ref = sum(1 for _, stem, _, _ in fs if not stem.endswith("-noref"))
        parts = []
        if n_ref:
            n_all = data.by_kind.get(kind, {}).get("evaluated", n_ref)
            parts.append(f"{n_ref} of {n_all} evaluated event{'s' if n_all != 1 else ''} "
                         "shown, the worst by RMS error of the combined estimator")
        if len(fs) > n_ref:
            n_all = sum(1 for r in data.logs for st in r.proxy_stats
                        if st.event.kind == kind and st.evaluated)
            parts.append(f"{len(fs) - n_ref} of {n_all} event{'s' if n_all != 1 else ''} "
                         "of logs <b>without a measured reference</b>, the largest "
                         "deviation of the combined estimator from the stand-in")
        s.append(f"<h3>{E(lab)}</h3><p class=\"sub\">" + "; ".join(parts) + ".</p>")
        s += [H.figure_html(png, cap, fig_files(stem)) for _, stem, cap, png in fs]
    if not s:
        s.append("<p>No event could be evaluated.</p>")
    sections.append(("comparisons", "Estimator comparisons per event", "\n".join(s)))
    s = [H.figure_html(png, cap, fig_files(stem)) for _, stem, cap, png in figs_in("errors")]
    if not s:
        s.append("<p>No log has a reference torque: no error distribution.</p>")
    sections.append(("errors", "Error distribution", "\n".join(s)))

    # calibration
    s = []
    cal_figs = figs_in("calibration")
    if not any(stem == "sensor-inertia" for _, stem, _, _ in cal_figs):
        s.append('<div class="note">No torque-sensor inertia figure: no log has a '
                 "flywheel torque sensor with clutch-open windows, or the fit failed "
                 "(see the notes in the summary).</div>")
    s += [H.figure_html(png, cap, fig_files(stem)) for _, stem, cap, png in cal_figs]
    crow = []
    for r in data.logs:
        crow.append((f"{r.name}: C_i start value", f"{r.estimates.torque_constant:.4f} "
                     f"({r.estimates.torque_constant_source})"))
        if "torque_constant" in r.estimates.columns:
            ci = r.estimates.columns["torque_constant"]
            crow.append((f"{r.name}: C_i at the end", f"{float(ci[-1]):.4f}"))
        truth = (r.log.meta.get("truth") or {})
        if truth:
            crow.append((f"{r.name}: simulator truth",
                         ", ".join(f"{k} = {v:.4g}" for k, v in truth.items())))
    s.append(H.kv_table(crow))
    sections.append(("calibration", "Calibration results", "\n".join(s)))

    # provenance
    import matplotlib
    import scipy

    prov = [("clutchcal", __version__), ("command", command or "(library call)"),
            ("generated", _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")),
            ("Python / numpy / scipy / matplotlib",
             f"{platform.python_version()} / {np.__version__} / {scipy.__version__} / "
             f"{matplotlib.__version__}"),
            ("derivatives", ", ".join(sorted({r.estimates.derivative for r in data.logs})))]
    for rec in records:
        prov.append((f"input {rec.get('source')}",
                     f"SHA-256 {rec.get('sha256', '')} ({rec.get('hashed', 'file')})"))
    for key, path in inputs.items():   # params, calibration, map, dbc files
        if path and not key.endswith("_sha256"):
            prov.append((f"{key} {path}", f"SHA-256 {inputs.get(key + '_sha256', '')}"))
    prov.append(("files", "rms.json (same keys as estimate --metrics), rms.csv, rms.md, "
                 "events.csv, figures/*.png and *." + "/".join(f for f in formats
                                                              if f != "png")))
    sections.append(("provenance", "Provenance", H.kv_table(prov)))

    title = "Engine clutch torque estimation report"
    sub = (", ".join(r.name for r in data.logs[:4]) + (" …" if len(data.logs) > 4 else "")
           + (f" · reference {REF(ov['reference'])}" if ov["rms_nm"]
              else " · no measured reference"))
    return H.page(title, sections, sub)


def REF(name: str) -> str:
    from clutchcal.report.style import REFERENCE_LABELS

    return REFERENCE_LABELS.get(name, name)


def prepare_dir(path: str | Path, *, force: bool, create: bool = True) -> Path:
    """Refuse a non-empty ``path`` without ``force``, or one that is a file; create it if
    missing (``create=False``: only check, so that a command can refuse early without
    leaving an empty directory behind when its work then fails)."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ClutchcalError("output exists and is not a directory", path=p)
        if any(p.iterdir()) and not force:
            raise OutputExistsError(p)
    elif create:
        try:
            p.mkdir(parents=True)
        except OSError as e:
            raise ClutchcalError(f"cannot create the output directory: {e.strerror}",
                                 path=p) from None
    return p


#: What ``clutchcal report`` writes, and so what ``--force`` may delete when a new
#: report leaves it out: these names at the top, and figures/ files of these types.
OWN_FILES = ("index.html", "rms.json", "rms.csv", "rms.md", "events.csv")
OWN_FIGURE_SUFFIXES = (".png", ".svg", ".pdf")


def stale_files(path: str | Path, keep) -> list[Path]:
    """Files of an earlier report under ``path`` that a report writing ``keep`` (names
    relative to ``path``) would leave behind: only names of :data:`OWN_FILES` and
    ``figures/*`` of :data:`OWN_FIGURE_SUFFIXES`, never anything else (no other file,
    no directory, nothing below ``figures/``'s own subdirectories)."""
    p = Path(path)
    keep = set(keep)
    out = [p / n for n in OWN_FILES if n not in keep]
    fig = p / "figures"
    if fig.is_dir() and not fig.is_symlink():
        out += sorted(f for f in fig.iterdir() if f.suffix.lower() in OWN_FIGURE_SUFFIXES
                      and f"figures/{f.name}" not in keep)
    return [f for f in out if f.is_symlink() or f.is_file()]


def write_report(report: Report, path: str | Path, *, force: bool = False) -> Path:
    """Write the report's files under ``path`` (see :func:`prepare_dir`); each file is
    written atomically, ``index.html`` last. Then the files of an earlier report that
    this one does not have (:func:`stale_files`) are deleted, so the directory holds
    one report; nothing else in it is touched."""
    p = prepare_dir(path, force=force)
    names = sorted(report.files, key=lambda n: (n == "index.html", n))
    for name in names:
        target = p / name
        target.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(target, report.files[name], force=True)
    for f in stale_files(p, report.files):
        try:
            f.unlink()
        except FileNotFoundError:  # pragma: no cover - raced away
            pass
        except OSError as e:
            raise ClutchcalError(f"cannot delete a file of the earlier report: "
                                 f"{e.strerror}", path=f) from None
    return p
