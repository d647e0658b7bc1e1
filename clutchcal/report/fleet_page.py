"""The fleet page: which estimator to trust on which kind of vehicle.

Built from one small :class:`~clutchcal.evaluation.fleet.FleetRow` per log (the per-log work
runs where the logs are read; only these rows reach the page). Sections: the summary
per estimator (pooled, median, worst, against forward), the table per log (vehicle,
transmission, gears, raster, RMS per estimator, fitted values against the truth where
the fleet's manifest has it), the distributions, calibration errors, and the failed logs
with their one-line errors. The worst logs link to their own report pages.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

from clutchcal.evaluation.fleet import COMPARE_WITH, FleetRow, estimators_of
from clutchcal.evaluation.health import CI_NOT_LEARNT, ci_learnt
from clutchcal.report.html import _n, esc, page
from clutchcal.report.style import short

#: Vehicle columns of the per-log table: (describe key, heading, format).
_DESCRIBE = (("transmission", "gearbox", ""), ("gears", "gears", ".0f"), ("rate", "Hz", ".0f"),
             ("mass", "mass [kg]", ".0f"))
#: Fitted quantities shown beside their truth: (key, heading, format).
_FITS = (("torque_constant", "C_i", ".3f"), ("sensor_inertia", "J_s", ".4f"),
         ("equivalent_inertia", "J_v", ".1f"), ("shaft_stiffness", "k_o", ".0f"))


def _ratio_cell(r: FleetRow, name: str) -> str:
    v, f = r.rms_nm.get(name), r.rms_nm.get(COMPARE_WITH)
    if v is None or not f or name == COMPARE_WITH or not math.isfinite(v):
        return ""
    q = v / f
    style = ' style="color:#b00"' if q > 1.05 else (' style="color:#070"' if q < 0.95 else "")
    return f'<span{style}> ({q:.2f}×)</span>'


def summary_html(summary: Mapping[str, Any]) -> str:
    """The per-estimator summary table."""
    out = ['<table><tr><th>estimator</th><th class="n">logs</th>'
           '<th class="n">pooled RMS [N·m]</th><th class="n">median</th>'
           '<th class="n">worst</th><th class="n">median ÷ forward</th>'
           '<th class="n">worse than forward</th><th class="n">by &gt; 5 %</th></tr>']
    for name, s in summary["estimators"].items():
        ratio = s["median_ratio_to_forward"]
        out.append(
            f"<tr><td>{esc(short(name))}</td><td class=\"n\">{s['logs']}</td>"
            f"<td class=\"n\">{_n(s['pooled_rms_nm'], '.2f')}</td>"
            f"<td class=\"n\">{_n(s['median_rms_nm'], '.2f')}</td>"
            f"<td class=\"n\" title=\"{esc(s['worst_log'])}\">{_n(s['worst_rms_nm'], '.2f')}</td>"
            f"<td class=\"n\">{'' if ratio is None else f'{ratio:.3f}'}</td>"
            f"<td class=\"n\">{'' if name == COMPARE_WITH else s['worse_than_forward']}</td>"
            f"<td class=\"n\">{'' if name == COMPARE_WITH else s['worse_than_forward_by_5pct']}"
            "</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def health_html(rows: Sequence[FleetRow]) -> str:
    """Per estimator: how many logs each health verdict, and the ±2σ band coverage
    over the logs with a reference (median and lowest) — issue 20."""
    import numpy as np

    names = list(dict.fromkeys(k for r in rows for k in (*r.health, *r.coverage_pct)))
    if not names:
        return "<p>No health verdicts.</p>"
    out = ['<table><tr><th>estimator</th><th class="n">ok</th><th class="n">doubtful</th>'
           '<th class="n">not usable</th><th class="n">band coverage, median [%]</th>'
           '<th class="n">lowest</th><th class="n">logs below 90 %</th></tr>']
    for k in names:
        v = [r.health.get(k) for r in rows]
        cov = np.array([r.coverage_pct[k] for r in rows if k in r.coverage_pct
                        and r.coverage_pct[k] is not None], dtype=float)
        cells = "".join(f'<td class="n">{v.count(x)}</td>'
                        for x in ("ok", "doubtful", "not usable"))
        if cov.size:
            cells += (f'<td class="n">{np.median(cov):.1f}</td><td class="n">'
                      f'{cov.min():.1f}</td><td class="n">{int((cov < 90).sum())}</td>')
        else:
            cells += '<td></td><td></td><td></td>'
        out.append(f"<tr><td>{esc(short(k))}</td>{cells}</tr>")
    out.append("</table>")
    return "\n".join(out)


def rows_html(rows: Sequence[FleetRow], links: Mapping[str, str]) -> str:
    """Per log, two tables narrow enough for the page: the RMS per estimator (its ratio
    to forward beneath), then the vehicle and the fitted values against the truth."""
    names = estimators_of(rows)
    fits = [f for f in _FITS if any(f[0] in r.fitted or f[0] in r.truth for r in rows)]

    def log_cell(r: FleetRow) -> str:
        log = esc(r.log)
        if r.log in links:
            log = f'<a href="{esc(links[r.log])}">{log}</a>'
        return f'<td>{esc(r.vehicle)}</td><td style="word-break:break-all">{log}</td>'

    head = "".join(f'<th class="n">{esc(short(n))}</th>' for n in names)
    out = ['<h3>RMS error per log [N·m]</h3><p class="sub">Beneath each figure: its '
           "ratio to the forward observer's.</p>",
           f"<table><tr><th>vehicle</th><th>log</th>{head}</tr>"]
    for r in rows:
        if r.error is not None:
            out.append(f"<tr>{log_cell(r)}<td colspan=\"{max(len(names), 1)}\" "
                       f'style="color:#b00">{esc(r.error)}</td></tr>')
            continue
        cells = "".join(f'<td class="n">{_n(r.rms_nm.get(n), ".2f")}'
                        f"{_ratio_cell(r, n).replace(' (', '<br>(')}</td>" for n in names)
        out.append(f"<tr>{log_cell(r)}{cells}</tr>")
    out.append("</table>")
    head = "".join(f"<th>{esc(h)}</th>" for _, h, _ in _DESCRIBE)
    head += "".join(f'<th class="n">{esc(h)}<br>fit / true</th>' for _, h, _ in fits)
    out += ['<h3>Vehicle and fitted values per log</h3><p class="sub">Fitted values come '
            "from the vehicle's <code>calibration.toml</code> beside its logs (C_i, where "
            "there is none, from the log's own idle charging); true values from the "
            "fleet's manifest.</p>",
            f"<table><tr><th>vehicle</th><th>log</th>{head}</tr>"]
    for r in rows:
        cells = "".join(f"<td>{_n(r.describe.get(k), fmt) if fmt else esc(r.describe.get(k, ''))}"
                        "</td>" for k, _, fmt in _DESCRIBE)
        for k, _, fmt in fits:
            v, t = r.fitted.get(k), r.truth.get(k)
            if k == "torque_constant" and not ci_learnt(
                    r.describe.get("torque_constant_source", "")):
                fit = f'<span style="color:#777">{esc(CI_NOT_LEARNT)}</span>'
            else:
                fit = _n(v, fmt) if v is not None else "–"
            cells += (f'<td class="n">{fit}' + (f' / {_n(t, fmt)}' if t is not None else "")
                      + "</td>")
        out.append(f"<tr>{log_cell(r)}{cells}</tr>")
    out.append("</table>")
    return "\n".join(out)


def fleet_html(rows: Sequence[FleetRow], summary: Mapping[str, Any], *,
               figures: Sequence[str] = (), links: Mapping[str, str] | None = None,
               subtitle: str = "") -> str:
    """The whole fleet page (``figures``: HTML of embedded figures)."""
    links = dict(links or {})
    sections = [("summary", "Estimators over the fleet", summary_html(summary)
                 + '<p class="sub">Pooled: every sample of every log weighs the same. '
                 '"Worse than forward": logs on which the estimator\'s RMS error exceeds '
                 "the forward observer's (eq. 15–16).</p>")]
    sections.append(("health", "Health and band coverage", health_html(rows)
                     + '<p class="sub">Verdicts use no truth (see each log\'s report); '
                     "coverage: share of the RMS window inside the estimator's ±2σ "
                     "band, 90–98 % for a calibrated band.</p>"))
    if figures:
        sections.append(("distributions", "Distributions", "\n".join(figures)))
    sections.append(("logs", "Per log", rows_html(rows, links)))
    failed = summary.get("failed") or []
    if failed:
        items = "".join(f"<li><code>{esc(f['log'])}</code>: {esc(f['error'])}</li>"
                        for f in failed)
        sections.append(("failed", f"Failed logs ({len(failed)})", f"<ul>{items}</ul>"))
    return page("clutchcal fleet report", sections, subtitle=subtitle)


def fleet_csv(rows: Sequence[FleetRow], summary: Mapping[str, Any]) -> str:
    """One row per (log, estimator), then pooled, median and worst rows per estimator.

    Columns: scope, log, vehicle, estimator, rms_nm, improvement_pct, ratio_to_forward,
    samples, error.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scope", "log", "vehicle", "estimator", "rms_nm", "improvement_pct",
                "ratio_to_forward", "samples", "error"])
    for r in rows:
        if r.error is not None:
            w.writerow(["log", r.log, r.vehicle, "", "", "", "", "", r.error])
            continue
        f = r.rms_nm.get(COMPARE_WITH)
        for name, v in r.rms_nm.items():
            q = v / f if f and v is not None and math.isfinite(v) else None
            w.writerow(["log", r.log, r.vehicle, name, _n(v, ".4f"),
                        _n(r.improvement_pct.get(name), ".2f"), _n(q, ".4f"), r.samples, ""])
    for name, s in summary["estimators"].items():
        w.writerow(["pooled", "", "", name, _n(s["pooled_rms_nm"], ".4f"), "", "", "", ""])
        w.writerow(["median", "", "", name, _n(s["median_rms_nm"], ".4f"), "",
                    _n(s["median_ratio_to_forward"], ".4f"), "", ""])
        w.writerow(["worst", s["worst_log"], "", name, _n(s["worst_rms_nm"], ".4f"), "",
                    _n(s["worst_ratio_to_forward"], ".4f"), "", ""])
    return buf.getvalue()
