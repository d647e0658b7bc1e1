"""What a log holds: sources, units, rates, time span, coverage; what a map resolves.

Used by ``clutchcal channels``. Pure over :class:`Sources`; formatting as text is
:func:`format_summary`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from clutchcal.errors import ClutchcalError
from clutchcal.ingest import resample as rs
from clutchcal.ingest.build import _attach_time, resolve, table_time_spec, unit_problem
from clutchcal.ingest.channel_map import ChannelMap
from clutchcal.ingest.sources import Sources, describe
from clutchcal.signals import SIGNALS


@dataclass(frozen=True)
class Summary:
    """A log's contents.

    Attributes
    ----------
    path, meta : the file and what its reader found
    rows : one dict per source: name, unit, samples, rate_hz, start_s, stop_s, coverage
    resolved : canonical name -> the source or expression it comes from
    missing : canonical name -> source names the map asks for that the log lacks
    absent : canonical signals neither mapped nor found by name
    note : why the sources have no time (e.g. a table without a time column), or ""
    unit_errors : canonical name -> why its unit cannot become SI (what ``estimate``
        would refuse; the same check)
    """

    path: str
    meta: dict[str, Any]
    rows: list[dict[str, Any]]
    resolved: dict[str, str]
    missing: dict[str, tuple[str, ...]]
    absent: tuple[str, ...]
    note: str = ""
    unit_errors: dict[str, str] = field(default_factory=dict)


def _coverage(t: np.ndarray, span: float) -> float:
    if t.shape[0] < 2 or not span > 0:
        return float("nan")
    t = np.sort(t[np.isfinite(t)])
    step = float(np.median(np.diff(t)))
    gaps = rs.gap_intervals(t, rs.GAP_FACTOR * step)
    covered = (t[-1] - t[0]) - float(np.sum(gaps[:, 1] - gaps[:, 0])) if gaps.size \
        else t[-1] - t[0]
    return min(1.0, covered / span)


def summarize(sources: Sources, cmap: ChannelMap | None = None) -> Summary:
    """Describe every source and which canonical signals resolve."""
    note = ""
    try:
        series = _attach_time(sources, cmap)
    except ClutchcalError as e:
        series, note = dict(sources.series), e.what
    rows = []
    for name, s in series.items():
        row = {"name": name, **describe(s)}
        rows.append(row)
    starts = [r["start_s"] for r in rows if np.isfinite(r["start_s"])]
    stops = [r["stop_s"] for r in rows if np.isfinite(r["stop_s"])]
    span = (max(stops) - min(starts)) if starts else float("nan")
    for row in rows:
        s = series[row["name"]]
        row["coverage"] = (_coverage(s.time[np.isfinite(s.values)], span)
                           if s.time is not None else float("nan"))
    res = resolve(sources, cmap)
    resolved = {k: (v.expr.text if v.expr is not None else v.source)
                for k, v in res.specs.items()}
    missing = dict(res.missing)
    if sources.tabular:
        spec = table_time_spec(sources, cmap)
        if spec is not None:
            resolved["time"] = spec.expr.text if spec.expr is not None else spec.source
            missing.pop("time", None)
    absent = tuple(n for n in SIGNALS if n not in resolved and n not in missing)
    known = sources.with_aliases(series)
    unit_errors = {}
    for canon, spec in res.specs.items():
        if canon != "time" and all(s in known for s in spec.sources):
            e = unit_problem(spec, known, path=sources.path)
            if e is not None:
                unit_errors[canon] = e.what
    return Summary(sources.path, dict(sources.meta), rows, resolved, missing, absent, note,
                   unit_errors)


def _num(x: float, fmt: str) -> str:
    return format(x, fmt) if np.isfinite(x) else "-"


def format_summary(s: Summary, *, with_map: bool) -> str:
    """The summary as a text table."""
    lines = [f"{s.path}: {s.meta.get('format', '?')}, {len(s.rows)} sources"]
    skipped = {k: v for k, v in s.meta.items() if k.startswith("skipped") and v}
    for k, v in skipped.items():
        lines.append(f"  {k.replace('_', ' ')}: {v}")
    if s.note:
        lines.append(f"  note: {s.note}")
    w = max([len(r["name"]) for r in s.rows] + [6])
    lines.append(f"{'source':<{w}}  {'unit':<8} {'samples':>9} {'rate Hz':>9} "
                 f"{'start s':>10} {'stop s':>10} {'coverage':>8}")
    for r in s.rows:
        lines.append(f"{r['name']:<{w}}  {r['unit'] or '-':<8} {r['samples']:>9d} "
                     f"{_num(r['rate_hz'], '.1f'):>9} {_num(r['start_s'], '.3f'):>10} "
                     f"{_num(r['stop_s'], '.3f'):>10} {_num(100 * r['coverage'], '.0f') + '%' if np.isfinite(r['coverage']) else '-':>8}")
    lines.append("")
    lines.append("canonical signals" + (" (map and same-named sources):" if with_map
                                        else " (same-named sources):"))
    for k, v in s.resolved.items():
        lines.append(f"  {k:<22} <- {v}")
    for k, v in s.missing.items():
        lines.append(f"  {k:<22} MISSING: {', '.join(v)} not in the log")
    for k, v in s.unit_errors.items():
        lines.append(f"  {k:<22} UNIT: {v}")
    if s.absent:
        lines.append("not found: " + ", ".join(s.absent))
    return "\n".join(lines)
