"""From a reader's :class:`Sources` to a canonical :class:`Log` on one time base.

Steps: find the time of row-aligned (table) sources; choose for every canonical signal
the map's rule or a same-named source; repair timestamps (sort, drop repeats, warn with
counts); lay one uniform raster over the span that every used source covers, leaving
out gaps (on the raster of a source logged on one, if any); hold the sources with
delivery instants between them (a sample holds the value the bus last gave) and flags
and enums, interpolate the continuous columns of a dense table; evaluate expressions;
scale, offset and convert to SI; make flags 0/1; keep every signal's delivery
instants (:attr:`clutchcal.signals.Log.updates`,
:func:`clutchcal.ingest.deliveries.delivery_instants`).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np

from clutchcal.errors import ChannelMapError, LogFormatError
from clutchcal.ingest import resample as rs
from clutchcal.ingest import units as un
from clutchcal.ingest.channel_map import ChannelMap, SignalSpec
from clutchcal.ingest.deliveries import (
    delivery_instants,
    raster_source,
    timed_sources,
)
from clutchcal.ingest.liblog import warn as _warn
from clutchcal.ingest.sources import Series, Sources, leaf_name
from clutchcal.signals import ENUM, FLAG, SIGNALS, Log, is_held


@dataclass(frozen=True)
class Resolution:
    """Which canonical signals a log can give, and from what.

    Attributes
    ----------
    specs : canonical name -> the rule that makes it (map or same-named source)
    missing : canonical name -> source names the map asks for but the log lacks
    """

    specs: Mapping[str, SignalSpec]
    missing: Mapping[str, tuple[str, ...]]


def _same_named(names: list[str]) -> dict[str, str]:
    """Canonical name -> source, by exact name, else by a unique last component."""
    out = {n: n for n in names if n in SIGNALS}
    by_leaf: dict[str, list[str]] = {}
    for n in names:
        by_leaf.setdefault(leaf_name(n), []).append(n)
    for canon in SIGNALS:
        if canon not in out and len(by_leaf.get(canon, ())) == 1:
            out[canon] = by_leaf[canon][0]
    return out


def resolve(sources: Sources, cmap: ChannelMap | None) -> Resolution:
    """Rules for every canonical signal the map or the source names give."""
    names = list(sources.series)
    specs: dict[str, SignalSpec] = {}
    missing: dict[str, tuple[str, ...]] = {}
    mapped = cmap.signals if cmap is not None else {}
    for canon, src in _same_named(names).items():
        if canon not in mapped:
            specs[canon] = SignalSpec(canon, source=src)
    for canon, spec in mapped.items():
        absent = tuple(s for s in spec.sources if not sources.has(s))
        if absent:
            missing[canon] = absent
        else:
            specs[canon] = spec
    order = {n: i for i, n in enumerate(SIGNALS)}
    return Resolution(dict(sorted(specs.items(), key=lambda kv: order[kv[0]])), missing)


def table_columns(names: list[str], cmap: ChannelMap | None) -> list[str] | None:
    """The columns of a table that :func:`build_log` can use with ``cmap``: the map's
    sources, same-named and time-like columns; None (all) when the map names a column
    the table lacks (the error lists similar names from all of them)."""
    if cmap is None:
        return None
    want = {s for spec in cmap.signals.values() for s in spec.sources}
    if not want <= set(names):
        return None
    for n in names:
        if n in SIGNALS or leaf_name(n) in SIGNALS or n == "time" \
                or guess_time_column({n: None}) is not None:
            want.add(n)
    return [n for n in names if n in want]


def _missing_error(sources: Sources, cmap: ChannelMap | None, canon: str,
                   absent: tuple[str, ...]) -> ChannelMapError:
    src = absent[0]
    where = f"channel map {cmap.path}: " if cmap is not None and cmap.path else ""
    if src in (sources.meta.get("dropped_columns") or ()):
        return ChannelMapError(f"{where}signal {canon}: column {src!r} is not numeric "
                               "(text)", path=sources.path)
    buses = sorted(n[:-len(src) - 1] for n in sources.series
                   if n.endswith("." + src) and "." not in n[:-len(src) - 1])
    if len(buses) > 1:
        return ChannelMapError(
            f"{where}signal {canon}: source {src!r} is carried by {len(buses)} buses "
            f"({', '.join(buses)})", path=sources.path,
            hint="name the one to use: " + " or ".join(f"{b}.{src}" for b in buses))
    close = difflib.get_close_matches(src, [*sources.series, *sources.aliases], n=3,
                                      cutoff=0.5)
    hint = ("similar: " + ", ".join(close)) if close else \
        f"`clutchcal channels {sources.path}` lists what the log holds"
    return ChannelMapError(f"{where}signal {canon}: source {src!r} is not in the log",
                           path=sources.path, hint=hint)


_TIME_NAMES = {"t", "time", "timestamp", "zeit", "time_s", "timestamps"}


def guess_time_column(series: Mapping[str, Series]) -> tuple[str, str | None] | None:
    """A column that is plainly time (``time``, ``Time [ms]``, ``t (s)``), and its unit."""
    if "time" in series:
        return None
    for name in series:
        m = re.fullmatch(r"\s*([A-Za-z_]+)\s*(?:[\[(]\s*([^\])]*)\s*[\])])?\s*", name)
        if m and m.group(1).lower() in _TIME_NAMES:
            unit = m.group(2)
            if unit is None or un.dimension(unit) == un.TIME:
                return name, unit
    return None


def table_time_spec(sources: Sources, cmap: ChannelMap | None) -> SignalSpec | None:
    """Where the time of row-aligned sources comes from: the map's ``[signals.time]``,
    else a column that is plainly time (:func:`guess_time_column`), else ``time``;
    None if there is none."""
    spec = cmap.signals.get("time") if cmap is not None else None
    if spec is not None:
        return spec
    guess = guess_time_column(sources.series)
    if guess is not None:
        return SignalSpec("time", source=guess[0], unit=guess[1])
    return SignalSpec("time", source="time") if "time" in sources.series else None


def _table_time(sources: Sources, cmap: ChannelMap | None) -> np.ndarray:
    """The time column [s] of row-aligned sources."""
    spec = table_time_spec(sources, cmap)
    if spec is None:
        raise LogFormatError("no time column", path=sources.path,
                             hint='name it time [s], or map it: [signals.time] '
                             'source = "COLUMN" unit = "s"')
    for s in spec.sources:
        if s not in sources.series:
            raise _missing_error(sources, cmap, "time", (s,))
    env = {s: sources.series[s].values for s in spec.sources}
    unit = spec.unit or (sources.series[spec.source].unit if spec.source else None)
    # times that are not finite (a signalling NaN raises numpy's "invalid value" in any
    # arithmetic) are dropped and counted when the log is built (fix_time)
    with np.errstate(invalid="ignore", over="ignore"):
        v = spec.expr.evaluate(env) if spec.expr is not None else env[spec.source]
        v = v * spec.scale + spec.offset if spec.scale != 1.0 else v + spec.offset
        return un.to_si(v, unit, "s", signal="time", path=sources.path)


def _attach_time(sources: Sources, cmap: ChannelMap | None) -> dict[str, Series]:
    series = dict(sources.series)
    if not sources.tabular:
        if cmap is not None and "time" in cmap.signals:
            raise ChannelMapError("signals.time: this log's sources carry their own "
                                  "timestamps; time cannot be mapped", path=sources.path)
        return series
    t = _table_time(sources, cmap)
    return {k: Series(s.values, t, s.unit, s.flag) if s.time is None else s
            for k, s in series.items()}


def _clean(series: Mapping[str, Series], used: set[str]) -> tuple[dict[str, Series], dict]:
    """Repaired copies of the used series; counts of what was repaired."""
    fixes: dict[int, tuple[rs.TimeFix, np.ndarray, bool]] = {}
    counts = {"backward": 0, "duplicate": 0, "invalid_time": 0}
    out = {}
    for name in sorted(used):
        s = series[name]
        key = id(s.time)
        if key not in fixes:
            fix = rs.fix_time(s.time)
            same = fix.order.shape[0] == s.time.shape[0] and not fix.backward
            fixes[key] = fix, (s.time if same else s.time[fix.order]), same
            counts["backward"] += fix.backward
            counts["duplicate"] += fix.duplicate
            counts["invalid_time"] += fix.invalid
        fix, t, same = fixes[key]
        v = np.asarray(s.values, dtype=np.float64)
        v = v if same else v[fix.order]
        with np.errstate(invalid="ignore", over="ignore"):  # inf - inf: the check
            finite = np.isfinite(v.sum())
        if not finite:  # a finite sum: every value finite
            ok = np.isfinite(v)
            t, v = t[ok], v[ok]
        out[name] = Series(v, t, s.unit, s.flag)
    return out, counts


def _flagify(v: np.ndarray, spec: SignalSpec) -> np.ndarray:
    if spec.threshold is not None:
        f = v > spec.threshold
    elif spec.equals is not None:
        f = np.isin(v, spec.equals)
    else:
        f = v != 0
    return (f != spec.invert).astype(np.float64)


def source_unit(spec: SignalSpec, series: Mapping[str, Series]) -> str | None:
    """The unit a signal's values are converted from: the map's, else the one the log
    states for its source when it is a known unit, else None (already SI)."""
    stated = series[spec.source].unit if spec.source is not None else None
    return spec.unit or (stated if stated and un.normalize(stated) in un.UNITS else None)


def unit_problem(spec: SignalSpec, series: Mapping[str, Series], path: object = None
                 ) -> ChannelMapError | None:
    """The error converting ``spec``'s values to SI would raise (the check of
    :func:`clutchcal.ingest.units.check_unit`), or None; flags and enums take no unit."""
    if SIGNALS[spec.name].kind in (FLAG, ENUM):
        return None
    try:
        un.check_unit(source_unit(spec, series), SIGNALS[spec.name].unit,
                      signal=spec.name, path=path)
    except ChannelMapError as e:
        return e
    return None


def _value(spec: SignalSpec, series: Mapping[str, Series], grid: np.ndarray,
           dt: float, params: Any, path: str, timed: frozenset = frozenset()
           ) -> tuple[np.ndarray, list[str]]:
    """The canonical signal on ``grid`` [SI], with warnings about units (``timed``:
    sources with delivery instants, held between deliveries)."""
    sig = SIGNALS[spec.name]
    held = is_held(spec.name)
    env = {}
    for s in spec.sources:
        se = series[s]
        if se.time is grid:  # the raster is the source's own time: its values, exact
            env[s] = se.values
        elif held or se.flag or s in timed:
            env[s] = rs.hold_previous(se.time, se.values, grid, tol=1e-3 * dt)
        else:
            env[s] = rs.interp_linear(se.time, se.values, grid)
    v = spec.expr.evaluate(env) if spec.expr is not None else env[spec.source]
    if spec.scale != 1.0 or spec.offset != 0.0:
        v = v * spec.scale + spec.offset
    notes = []
    stated = series[spec.source].unit if spec.source is not None else None
    if spec.unit and stated and not un.same_unit(spec.unit, stated) \
            and un.normalize(stated) in un.UNITS:
        notes.append(f"signal {spec.name}: the map says unit {spec.unit!r} but the log "
                     f"states {stated!r} for {spec.source}; using {spec.unit!r}")
    if sig.kind == FLAG:
        return _flagify(v, spec), notes
    if sig.kind == ENUM:
        if spec.neutral is not None:
            v = np.where(np.isin(v, spec.neutral), 0.0, v)
        return np.asarray(v, dtype=np.float64), notes
    unit = source_unit(spec, series)
    radius = params.vehicle.wheel_radius if params is not None else None
    return un.to_si(v, unit, sig.unit, signal=spec.name, wheel_radius=radius,
                    path=path), notes


def _nice_step(dt: float) -> float:
    """The raster step [s]: a median step rounded to whole microseconds (from 0.1 ms)."""
    return round(dt, 6) if dt >= 1e-4 else float(f"{dt:.6g}")


#: A ``rate`` more than this many times the fastest used signal's median rate warns.
UPSAMPLE_WARN = 4.0


def build_log(sources: Sources, channel_map: ChannelMap | None = None, *,
              params: Any = None, rate: float | None = None,
              gap_factor: float = rs.GAP_FACTOR) -> Log:
    """Map ``sources`` onto canonical signals on one uniform time base.

    Parameters
    ----------
    sources
        What a reader found in the file.
    channel_map
        The map's rules; canonical signals it leaves out come from same-named sources.
    params
        Vehicle parameters (``params.vehicle.wheel_radius`` [m] converts linear wheel
        speeds); None: the built-in default.
    rate
        Raster rate [Hz]; None: the fastest used source's median rate (a table whose
        time is already uniform keeps its own timestamps).
    gap_factor
        A step longer than this many raster steps (and the source's own median step)
        is a gap: no raster points inside, and a new segment after it.

    Raises
    ------
    ChannelMapError
        The map names a source the log lacks (naming the signal, the source and the file).
    LogFormatError
        No usable signal, no time, or sources that do not overlap in time.
    """
    if params is None:
        from clutchcal.params import default_params
        params = default_params()
    path = sources.path
    res = resolve(sources, channel_map)
    for canon, absent in res.missing.items():
        raise _missing_error(sources, channel_map, canon, absent)
    specs = {k: v for k, v in res.specs.items() if k != "time"}
    if not specs:
        raise LogFormatError("no canonical signals found", path=path,
                             hint="map them with --map MAP.toml; `clutchcal channels "
                             f"{path}` lists what the log holds")
    series = sources.with_aliases(_attach_time(sources, channel_map))
    used = {s for spec in specs.values() for s in spec.sources}
    clean, counts = _clean(series, used)
    empty = sorted(s for s in used if clean[s].time.shape[0] == 0)
    if empty:
        raise LogFormatError(f"source {empty[0]} has no valid samples", path=path)
    _warn_counts(counts, path)

    diffs: dict[int, np.ndarray] = {}  # sources of one table share their time array
    by_time: dict[int, float] = {}
    for s in used:
        t = clean[s].time
        if id(t) not in by_time:
            with np.errstate(over="ignore"):  # 1e308 - -1e308: inf, a gap as any other
                diffs[id(t)] = d = np.diff(t)
            by_time[id(t)] = float(np.median(d)) if d.shape[0] else float("nan")
    steps = {s: by_time[id(clean[s].time)] for s in used}
    finite_steps = [d for d in steps.values() if np.isfinite(d) and d > 0]
    if not finite_steps:
        raise LogFormatError("too few samples to make a time base", path=path)
    dt = 1.0 / rate if rate else _nice_step(min(finite_steps))
    if rate and min(finite_steps) > UPSAMPLE_WARN * dt:
        _warn(f"{path}: --rate {rate:g} Hz is {min(finite_steps) / dt:.0f}x the "
              f"fastest signal's own rate ({1 / min(finite_steps):.4g} Hz): "
              "upsampling adds samples, not information", stacklevel=3)
    start = max(clean[s].time[0] for s in used)
    stop = min(clean[s].time[-1] for s in used)
    if stop < start:
        raise LogFormatError("the signals do not overlap in time", path=path)
    if not rate and len({id(clean[s].time) for s in used}) > 1:
        base = raster_source(clean, used, diffs, by_time, dt, gap_factor)
        if base is not None:   # the raster of a source logged on one: its step, phase
            tb = clean[base].time
            d = diffs[id(tb)]
            dt = float(np.mean(d[d <= 1.5 * by_time[id(tb)]]))  # its steps, not gaps
            start = float(tb[min(int(np.searchsorted(tb, start - 1e-6 * dt)),
                                 tb.shape[0] - 1)])

    times = {id(clean[s].time): clean[s].time for s in used}
    shared = next(iter(times.values())) if len(times) == 1 else None
    if (shared is not None and not rate
            and rs.is_uniform(shared, dt, gap=gap_factor * dt, d=diffs[id(shared)])):
        grid = shared  # a uniform table keeps its own timestamps, values exact
        segs = rs.segments(grid, dt, d=diffs[id(shared)])
    else:
        gaps = [rs.gap_intervals(
            clean[s].time, gap_factor * max(dt, steps[s] if np.isfinite(steps[s]) else dt),
            d=diffs[id(clean[s].time)]) for s in sorted(used)]
        gaps = np.concatenate(gaps) if gaps else np.empty((0, 2))
        with np.errstate(over="ignore"):   # (an infinite span: the check)
            span = stop - start
            steps = span / dt
        if not steps < 2**52:   # steps no longer exact integers
            raise LogFormatError(f"the signals span {span:.6g} s, "
                                 f"{steps:.3g} steps of {dt:.6g} s",
                                 path=path, hint="are its timestamps damaged?")
        n, _ = rs.raster_steps(start, stop, dt, gaps)
        if not n <= MAX_RASTER:
            raise LogFormatError(
                f"the signals' time base would have {n:.3g} samples at {1 / dt:.6g} Hz, "
                f"more than the {MAX_RASTER:.0e} a log may have",
                path=path, hint="are its timestamps damaged? (or choose a slower --rate)")
        grid = rs.raster(start, stop, dt, gaps)
        segs = rs.segments(grid, dt)
    if grid.shape[0] < 2:
        raise LogFormatError("fewer than two samples on the common time base", path=path)

    timed = timed_sources(sources, series, used)
    # a source with delivery instants is held between them: a sample holds the value
    # the bus last gave, as a logger shows it and as the "new measurement" mask
    # (Log.fresh) reads it; linear interpolation would invent values between
    # deliveries, taken from the next one before it arrived
    out, notes = {}, []
    # numpy's overflow / invalid warnings (an expr that overflows, 0/0) would name no
    # signal: the values are checked below instead, and said per signal
    with np.errstate(all="ignore"):
        for canon, spec in specs.items():
            v, n = _value(spec, clean, grid, dt, params, path, timed)
            out[canon] = v
            notes += n
    updates = {canon: u for canon, spec in specs.items()
               if (u := delivery_instants(spec, clean, timed, grid)) is not None}
    grid, out, segs = _drop_not_finite(grid, out, segs, specs, dt, path)
    for n in notes:
        _warn(f"{path}: {n}", stacklevel=3)
    if len(segs) > 1:
        _warn(f"{path}: {len(segs) - 1} gap(s) in the data; estimators restart "
              f"after each", stacklevel=3)
    meta = dict(sources.meta)
    if isinstance(meta.get("sha256"), Future):  # hashed while the log was built
        meta["sha256"] = meta["sha256"].result()
    meta.update({"raster_s": dt, "gaps": len(segs) - 1,
                 "timestamps_repaired": counts,
                 "mapping": {k: (v.expr.text if v.expr else v.source)
                             for k, v in specs.items()}})
    if channel_map is not None and channel_map.path:
        meta["channel_map"] = channel_map.path
    return Log(grid, out, {k: SIGNALS[k].unit for k in out}, path, segs, meta, updates)


def _drop_not_finite(grid, out: dict, segs, specs: Mapping[str, SignalSpec], dt: float,
                     path: str):
    """Samples where a signal is NaN or infinite after the channel map (an expr that
    overflows or divides by zero) are left out of every signal: gaps, with a warning
    naming the signal. A signal not finite anywhere is a :class:`ChannelMapError`."""
    bad = None
    said = []
    for canon, v in out.items():
        with np.errstate(invalid="ignore", over="ignore"):
            if np.isfinite(v.sum()) if v.shape[0] else True:
                continue
        ok = np.isfinite(v)
        spec = specs[canon]
        how = f"expr {spec.expr.text!r}" if spec.expr is not None else f"source {spec.source}"
        if not ok.any():
            raise ChannelMapError(f"signal {canon} is not finite anywhere after the "
                                  f"channel map ({how})", path=path,
                                  hint="check its expr, scale and offset for overflow "
                                  "or division by zero")
        said.append(f"signal {canon} is not finite at {int((~ok).sum())} of "
                    f"{v.shape[0]} samples after the channel map ({how})")
        bad = ~ok if bad is None else bad | ~ok
    if bad is None:
        return grid, out, segs
    keep = ~bad
    if np.count_nonzero(keep) < 2:
        raise ChannelMapError(f"{said[0]}: fewer than two samples left", path=path)
    for line in said:
        _warn(f"{path}: {line}; left out as gaps", stacklevel=4)
    grid = grid[keep]
    return grid, {k: v[keep] for k, v in out.items()}, rs.segments(grid, dt)


#: the most samples a log's common time base may have (14 h at 1 kHz, 400 MB a
#: signal): damaged timestamps must not make a raster of gigabytes (a long gap costs
#: nothing, see resample.raster)
MAX_RASTER = 5e7


def _warn_counts(counts: Mapping[str, int], path: str) -> None:
    parts = []
    if counts["backward"]:
        parts.append(f"{counts['backward']} backward timestamp(s) sorted")
    if counts["duplicate"]:
        parts.append(f"{counts['duplicate']} duplicate timestamp(s) dropped")
    if counts["invalid_time"]:
        parts.append(f"{counts['invalid_time']} invalid timestamp(s) dropped")
    if parts:
        _warn(f"{path}: " + ", ".join(parts), stacklevel=4)
