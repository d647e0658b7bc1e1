"""The report's HTML page, assembled from the analysis and the rendered figures.

:func:`page` lays out the sections (summary, inputs, RMS tables, figures,
calibration, provenance) from a :class:`~clutchcal.report.compute.ReportData`; it
computes nothing (the numbers come from :mod:`.compute`, the figures from
:mod:`.plots`, the HTML pieces from :mod:`.html`).
"""

from __future__ import annotations

import datetime as _dt
import math
import platform

import numpy as np

from clutchcal import __version__
from clutchcal.evaluation.events import EVENT_KINDS
from clutchcal.evaluation.health import CI_NOT_LEARNT, ci_learnt
from clutchcal.report import html as H
from clutchcal.report.compute import ReportData
from clutchcal.report.style import label
from clutchcal.report.tables import lag_text


def _fmt_dur(s: float) -> str:
    return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min"


def page(data: ReportData, rendered, records, inputs, command, notes, formats, *,
         calibration_summary: str | None = None) -> str:
    """index.html: ``rendered`` is ``(section, stem, caption, png bytes)`` per figure,
    ``records`` the input record of each log, ``inputs`` the files given (see
    :func:`~clutchcal.report.build.build_report`), ``calibration_summary`` the table
    ``clutchcal calibrate`` prints for these logs
    (:meth:`~clutchcal.calibration.run.CalibrationRun.summary`)."""
    E = H.esc
    ov = data.overall
    multi = len(data.logs) > 1
    fig_files = lambda stem: ", ".join(f"figures/{stem}.{f}"  # noqa: E731
                                       for f in dict.fromkeys(("png", *formats)))
    figs_in = lambda sec: [x for x in rendered if x[0] == sec]  # noqa: E731
    sections = []

    # health: first, what to trust
    sections.append(("health", "Health", health_html(data)))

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
    ptab, given = [], file_keys(p.source)
    for tab, vals in p.to_dict().items():
        for k, v in vals.items():
            val = ", ".join(f"{x:g}" for x in v) if isinstance(v, list) else f"{v:g}"
            ptab.append((f"[{tab}] {k}", val + ("" if k in given.get(tab, ()) else
                                                 " (built-in default)")))
    n_file = sum(1 for _, v in ptab if not v.endswith("(built-in default)"))
    s.append(f"<details><summary>all {len(ptab)} parameters: {n_file} set by the "
             f"file, {len(ptab) - n_file} built-in defaults</summary>"
             f"{H.kv_table(ptab)}</details>")
    cal = data.calibration
    s.append("<h3>Calibration</h3>")
    if cal is None:
        c0 = {r.estimates.torque_constant_source for r in data.logs}
        s.append("<p>No calibration file given. C_i for the scaled nominal torque: "
                 + E("; ".join(sorted(x if ci_learnt(x) else CI_NOT_LEARNT
                                      for x in c0))) + ".</p>")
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
    s.append(observer_gains_html(data))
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
                    f'<td class="n">{lag_text(st.lag_s.get("combined", math.nan))}'
                    "</td></tr>")
        s.append(f"<details><summary>all {len(ev_rows)} detected events (combined "
                 "estimator; every estimator in events.csv and rms.json)</summary>"
                 "<table><tr><th>log</th><th>event</th><th class=\"n\">start [s]</th>"
                 "<th class=\"n\">end [s]</th><th class=\"n\">samples in window</th>"
                 "<th class=\"n\">RMS [N·m]</th><th class=\"n\">peak [N·m]</th>"
                 "<th class=\"n\">lag [ms]</th></tr>" + "".join(ev_rows)
                 + "</table></details>")
    if not s:
        s.append("<p>No event (launch, engagement, shift, ...) was detected in "
                 + ("these logs" if multi else "this log") + ".</p>")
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
    if calibration_summary:
        s.append("<h3>What <code>clutchcal calibrate</code> fits on these logs</h3>"
                 '<p class="sub">The same fits as <code>clutchcal calibrate</code> (no gain '
                 "tuning), with their standard errors; the figures below are drawn from "
                 "them.</p>" + summary_table(calibration_summary))
    s += [H.figure_html(png, cap, fig_files(stem)) for _, stem, cap, png in cal_figs]
    crow = []
    for r in data.logs:
        if not ci_learnt(r.estimates.torque_constant_source):
            crow.append((f"{r.name}: C_i", f"{CI_NOT_LEARNT}: the estimators used "
                         f"{r.estimates.torque_constant:.4f}, a placeholder, not a fit"))
        else:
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


def summary_table(text: str) -> str:
    """The fixed-width table ``clutchcal calibrate`` prints (a heading line, a line
    of dashes giving the column widths, then rows) as an HTML table, cell for cell."""
    E = H.esc
    lines = text.splitlines()
    if len(lines) < 3:
        return f"<pre>{E(text)}</pre>"
    spans, pos = [], 0
    for dash in lines[1].split("  "):
        spans.append((pos, pos + len(dash)))
        pos += len(dash) + 2
    spans[-1] = (spans[-1][0], None)

    def cells(line: str) -> list[str]:
        return [line[a:b].strip() for a, b in spans]

    head = "".join(f"<th>{E(c)}</th>" for c in cells(lines[0]))
    num = ' class="n"'
    body = "".join("<tr>" + "".join(
        f"<td{num if j in (1, 2) else ''}>{E(c)}</td>"
        for j, c in enumerate(cells(line))) + "</tr>" for line in lines[2:])
    return f"<table><tr>{head}</tr>{body}</table>"


def health_html(data: ReportData) -> str:
    """The health verdicts (:mod:`clutchcal.evaluation.health`): one row per log and
    estimator that is not ok, with its reasons; a line when all are ok."""
    E = H.esc
    rows, n, bad = [], 0, 0
    for r in data.logs:
        groups: dict[tuple, list[str]] = {}   # estimators with the same verdict, reasons
        for k, v in (r.health or {}).items():
            n += 1
            if v.verdict != "ok":
                bad += 1
                groups.setdefault((v.verdict, v.reasons), []).append(label(k))
        for (verdict, reasons), names in groups.items():
            rows.append(f"<tr><td>{E(r.name)}</td><td>{'<br>'.join(E(x) for x in names)}"
                        f"</td><td><b>{E(verdict)}</b></td><td>"
                        + "<br>".join(E(x) for x in reasons) + "</td></tr>")
    from clutchcal.evaluation.health import BUILTIN_VEHICLE, is_builtin_simulation

    warn = ""
    if data.params.source == "built-in default" and not all(
            is_builtin_simulation(r.log) for r in data.logs):
        warn = ('<div class="note"><b>Parameters of ' + E(BUILTIN_VEHICLE) + "</b>: no "
                "<code>--params</code> and no <code>params.toml</code> beside the log, so "
                "the estimators ran with the built-in simulated vehicle's inertias, "
                "ratios and noise model, not this vehicle's. Give its parameter file "
                "with <code>--params</code>.</div>")
    if not n:
        return warn + "<p>No health verdicts.</p>"
    head = (f"<p>{n - bad} of {n} estimator verdicts are <b>ok</b> (no ground truth "
            "used: the filter's innovations, gating, fallbacks, the agreement of "
            "independent estimators, the log's rates and where the parameters came "
            "from).</p>")
    if not rows:
        return warn + head
    return warn + head + ("<table><tr><th>log</th><th>estimator</th><th>verdict</th>"
                   "<th>reasons, and what to fix</th></tr>" + "".join(rows) + "</table>")


def observer_gains(data: ReportData) -> list[tuple[str, str, str]]:
    """The observer gains the estimators ran with: ``(key, value, where from)``, the
    calibration's where it has the key, else the parameter file's (or the built-in
    default's)."""
    p = data.params
    cal = data.calibration
    used = (cal.apply(p) if cal is not None else p).to_dict()["observer"]
    tuned = cal.observer if cal is not None else {}
    builtin = str(p.source).startswith("built-in") or p.source in ("", "default")
    given = file_keys(p.source).get("observer", set()) if not builtin else set()
    out = []
    for k, v in used.items():
        val = ", ".join(f"{x:g}" for x in v) if isinstance(v, list) else f"{v:.5g}"
        src = ("calibration file" if k in tuned else f"parameter file ({p.source})"
               if k in given else "built-in default")
        out.append((f"[observer] {k}", val, src))
    return out


def file_keys(source) -> dict[str, set[str]]:
    """Table -> the keys a parameter file sets itself (the others are built-in
    defaults); empty when ``source`` is not a readable file."""
    from pathlib import Path

    from clutchcal.errors import ClutchcalError
    from clutchcal.params.load import read_toml

    try:
        if not Path(str(source)).is_file():
            return {}
        data = read_toml(source, what="parameter file")
    except (ClutchcalError, OSError):
        return {}
    return {t: set(v) for t, v in data.items() if isinstance(v, dict)}


def observer_gains_html(data: ReportData) -> str:
    """The table of :func:`observer_gains`, labelled."""
    E = H.esc
    rows = "".join(f"<tr><td>{E(k)}</td><td class=\"n\">{E(v)}</td><td>{E(src)}</td></tr>"
                   for k, v, src in observer_gains(data))
    n_cal = sum(1 for _, _, src in observer_gains(data) if src == "calibration file")
    return ("<h3>Observer gains used</h3><p class=\"sub\">What the estimators ran with: "
            + (f"{n_cal} from the calibration file, the others " if n_cal else "")
            + "from the parameters.</p><table><tr><th>gain</th><th class=\"n\">value"
            "</th><th>from</th></tr>" + rows + "</table>")


def REF(name: str) -> str:
    from clutchcal.report.style import REFERENCE_LABELS

    return REFERENCE_LABELS.get(name, name)


