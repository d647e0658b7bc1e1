"""The report's tables as text: rms.json, rms.csv, events.csv and rms.md.

``rms.json`` has the ``--metrics`` keys (docs/reference/conventions.md) at its top level, pooled over all
logs (for a single log: exactly what ``clutchcal estimate --metrics`` writes), and
beside them ``logs`` (each log's ``--metrics`` dictionary with its source and
SHA-256), ``event_types`` (per kind, pooled over logs) and ``events`` (every event
with its own RMS, peak error and lag per estimator).
"""

from __future__ import annotations

import csv
import io
import json
import math
from typing import Any

from clutchcal.evaluation.events import EVENT_KINDS
from clutchcal.report.compute import MAX_LAG, ReportData
from clutchcal.evaluation.metrics import BASELINE, json_safe
from clutchcal.report.style import label


def rms_dict(data: ReportData, inputs: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The content of rms.json."""
    out = dict(data.overall)
    logs = []
    for i, r in enumerate(data.logs):
        d = {"log": str(r.log.source), "source": str(r.log.source), "name": r.name}
        if inputs and i < len(inputs) and "sha256" in inputs[i]:
            d["sha256"] = inputs[i]["sha256"]
        d.update(r.metrics.to_dict())
        d["event_types"] = {k: dict(v, label=EVENT_KINDS[k]) for k, v in r.by_kind.items()}
        logs.append(d)
    out["logs"] = logs
    out["event_types"] = {k: dict(v, label=EVENT_KINDS[k]) for k, v in data.by_kind.items()}
    evs = []
    for r in data.logs:
        for s in r.event_stats:
            e = s.event
            evs.append({"log": r.name, "kind": e.kind, "label": e.label,
                        "t_start": round(e.t_start, 4), "t_end": round(e.t_end, 4),
                        "detail": e.detail, "samples": s.samples, "rms_nm": s.rms_nm,
                        "peak_error_nm": s.peak_error_nm, "lag_s": s.lag_s})
    out["events"] = evs
    return json_safe(out)


def rms_json(data: ReportData, inputs=None) -> str:
    """rms.json text (NaN written as null)."""
    return json.dumps(rms_dict(data, inputs), indent=2, ensure_ascii=False) + "\n"


def lag_text(lag_s: float | None, fmt: str = ".0f") -> str:
    """A lag [s] in ms; at the cross-correlation's search limit
    (:data:`clutchcal.report.compute.MAX_LAG`) ``"≥ 500"`` (``"≤ −500"``): the peak
    is at the edge, the lag is at least that, not that."""
    if lag_s is None or not math.isfinite(lag_s):
        return ""
    if abs(lag_s) >= MAX_LAG * (1 - 1e-9):
        return ("≥ " if lag_s > 0 else "≤ −") + format(1e3 * MAX_LAG, fmt)
    return _num(1e3 * lag_s, fmt)


def _num(v: float | None, fmt: str) -> str:
    if v is None or not math.isfinite(v):
        return ""
    out = format(v, fmt)
    return out[1:] if out.startswith("-") and float(out) == 0 else out


def rms_csv(data: ReportData) -> str:
    """rms.csv: one row per (scope, estimator).

    Scopes: ``all logs``, each log (``log``), each event kind pooled over logs
    (``event type``) and, for several logs, each event kind in each log
    (``log event type``). Columns:
    scope, log, event_kind, estimator, rms_nm, improvement_pct, peak_error_nm,
    lag_ms, samples, seconds.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scope", "log", "event_kind", "estimator", "rms_nm", "improvement_pct",
                "peak_error_nm", "lag_ms", "samples", "seconds"])
    ov = data.overall
    for k, v in ov["rms_nm"].items():
        w.writerow(["all logs", "", "", k, _num(v, ".4f"),
                    _num(ov["improvement_pct"].get(k), ".2f"), "", "",
                    ov["window"]["samples"], _num(ov["window"]["seconds"], ".3f")])
    for r in data.logs:
        m = r.metrics
        for k, v in m.rms_nm.items():
            w.writerow(["log", r.name, "", k, _num(v, ".4f"),
                        _num(m.improvement_pct.get(k), ".2f"), "", "", m.samples,
                        _num(m.seconds, ".3f")])
    scopes = [("event type", "", data.by_kind)]
    if len(data.logs) > 1:
        scopes += [("log event type", r.name, r.by_kind) for r in data.logs]
    for scope, name, by_kind in scopes:
        for kind, d in by_kind.items():
            for k, v in d["rms_nm"].items():
                w.writerow([scope, name, kind, k, _num(v, ".4f"),
                            _num(d["improvement_pct"].get(k), ".2f"),
                            _num(d["peak_error_nm"].get(k), ".3f"),
                            _num(1e3 * d["lag_s"].get(k, math.nan), ".1f"), d["samples"],
                            _num(d["seconds"], ".3f")])
    return buf.getvalue()


def events_csv(data: ReportData) -> str:
    """events.csv: one row per (event, estimator)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["log", "event_kind", "detail", "t_start", "t_end", "estimator", "rms_nm",
                "peak_error_nm", "lag_ms", "samples"])
    for r in data.logs:
        for s in r.event_stats:
            e = s.event
            if not s.evaluated:
                w.writerow([r.name, e.kind, e.detail, f"{e.t_start:.3f}", f"{e.t_end:.3f}",
                            "", "", "", "", s.samples])
            for k, v in s.rms_nm.items():
                w.writerow([r.name, e.kind, e.detail, f"{e.t_start:.3f}", f"{e.t_end:.3f}",
                            k, f"{v:.4f}", _num(s.peak_error_nm.get(k), ".3f"),
                            _num(1e3 * s.lag_s.get(k, math.nan), ".1f"), s.samples])
    return buf.getvalue()


# -- table rows shared by Markdown and HTML -------------------------------------------

def paper_rows(m: dict[str, Any]) -> list[tuple[str, str, str]]:
    """Rows of a Table 4/5 layout: ``(i. estimator, RMS, % improved)``."""
    names = list(m["rms_nm"])
    rows = []
    for i, k in enumerate(names, 1):
        imp = "–" if k == BASELINE else _num(m["improvement_pct"].get(k), ".1f")
        rows.append((f"{i}. {label(k)}", _num(m["rms_nm"][k], ".2f"), imp))
    return rows


def baseline_number(m: dict[str, Any]) -> str:
    """The row number of the baseline, for the column heading."""
    names = list(m["rms_nm"])
    return str(names.index(BASELINE) + 1) if BASELINE in names else "baseline"


def kind_matrix(data: ReportData, what: str, fmt: str, scale: float = 1.0,
                by_kind: dict[str, dict[str, Any]] | None = None
                ) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """Event kinds as columns, estimators as rows: ``(kinds, [(estimator, cells)])``
    (``by_kind``: one log's, default the pooled ``data.by_kind``)."""
    by_kind = data.by_kind if by_kind is None else by_kind
    kinds = list(by_kind)
    rows = []
    for k in data.estimators:
        cells = []
        for kind in kinds:
            v = by_kind[kind][what].get(k)
            cells.append(lag_text(v, fmt) if what == "lag_s" else
                         _num(None if v is None else v * scale, fmt))
        rows.append((k, cells))
    return kinds, rows


def _md_table(head: list[str], rows: list[list[str]], align: str) -> str:
    out = ["| " + " | ".join(head) + " |",
           "|" + "|".join((":---" if a == "l" else "---:") for a in align) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def rms_md(data: ReportData) -> str:
    """rms.md: the Table 4/5 layout over all logs and per log, then per event type."""
    parts = ["# Engine clutch torque estimation: RMS errors", ""]

    def paper(m: dict[str, Any], title: str) -> None:
        w = m["window"]
        parts.extend([f"## {title}", "",
                      f"Reference: {m['reference']}. Window: {w['description']}; "
                      f"{w['samples']} samples, {w['seconds']:.1f} s.", ""])
        parts.append(_md_table(["Estimator", "RMS error (N·m)",
                                f"% improved relative to {baseline_number(m)}"],
                               [list(r) for r in paper_rows(m)], "lrr"))
        parts.append("")

    def kinds_rms(by_kind: dict[str, dict[str, Any]], title: str) -> None:
        kinds = [k for k, d in by_kind.items() if d["evaluated"]]
        if not kinds:
            return
        _, rows = kind_matrix(data, "rms_nm", ".2f", 1.0, {k: by_kind[k] for k in kinds})
        parts.extend([f"### {title}", "",
                      _md_table(["Estimator"] + [f"{EVENT_KINDS[k]} "
                                                 f"({by_kind[k]['evaluated']})"
                                                 for k in kinds],
                                [[label(k), *c] for k, c in rows],
                                "l" + "r" * len(kinds)), ""])

    if data.overall["rms_nm"]:
        paper(data.overall, "All logs" if len(data.logs) > 1 else f"Log {data.logs[0].name}")
    else:
        parts.extend(["No log has a reference torque (clutch_torque_true or "
                      "flywheel_torque_raw): no RMS errors.", ""])
    if len(data.logs) > 1:
        for r in data.logs:
            if r.metrics.rms_nm:
                paper(r.metrics.to_dict(), f"Log {r.name}")
                kinds_rms(r.by_kind, f"Log {r.name}: RMS error per event type (N·m)")
            else:
                parts.extend([f"## Log {r.name}", "", "No reference torque: no RMS "
                              "errors.", ""])
    if any(d["evaluated"] for d in data.by_kind.values()):
        kinds = list(data.by_kind)
        head = ["Estimator"] + [EVENT_KINDS[k] for k in kinds]
        parts.extend(["## Per event type", "",
                      "Each event is evaluated on the samples of the overall window that "
                      "fall inside it; RMS is pooled over the events of a type, peak error "
                      "is the largest, lag the median (positive: the estimate is late).",
                      "", "Events (evaluated / detected): " + ", ".join(
                          f"{EVENT_KINDS[k]} {d['evaluated']}/{d['count']}"
                          for k, d in data.by_kind.items()), ""])
        for what, title, fmt, scale in (("rms_nm", "RMS error (N·m)", ".2f", 1.0),
                                        ("peak_error_nm", "Peak error (N·m)", ".1f", 1.0),
                                        ("lag_s", "Lag (ms)", ".0f", 1e3)):
            _, rows = kind_matrix(data, what, fmt, scale)
            parts.extend([f"### {title}", "",
                          _md_table(head, [[label(k), *c] for k, c in rows],
                                    "l" + "r" * len(kinds)), ""])
    return "\n".join(parts)
