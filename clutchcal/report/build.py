"""Building the report: analyse, draw, assemble, write.

The analysis is :mod:`.compute`, the figures :mod:`.plots`, the page :mod:`.page`;
this module runs them in order, renders the figures (in worker processes where there
are CPUs for it) and writes the files.

:func:`build_report` returns every output file as bytes (nothing is written);
:func:`write_report` puts them in a directory, atomically and only with ``force`` over
a non-empty one.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from clutchcal.errors import ClutchcalError, OutputExistsError
from clutchcal.evaluation.events import EVENT_KINDS
from clutchcal.outputs import write_bytes_atomic
from clutchcal.params import Params
from clutchcal.report import compute, tables
from clutchcal.report.compute import ReportData
from clutchcal.report.page import page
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
    out: list[tuple[Any, Any]] = []
    for kind in EVENT_KINDS:
        chosen = []
        for proxy in (False, True):
            cands = [(r, s) for r in data.logs
                     for s in (r.proxy_stats if proxy else r.event_stats)
                     if s.event.kind == kind and s.evaluated]
            cands.sort(key=lambda rs: -_rank_key(rs[1]))
            # a window already drawn under an earlier kind is not drawn again
            cands = [(r, st) for r, st in cands if not any(
                r2 is r and same_window(st.event, s2.event) for r2, s2 in out)]
            chosen += cands[:per_kind]
        chosen.sort(key=lambda rs: (data.logs.index(rs[0]), rs[1].event.t_start))
        out += chosen
    return out


#: Two events whose time windows overlap by this share of their union are one window.
SAME_WINDOW = 0.7


def same_window(a, b) -> bool:
    """Whether events ``a`` and ``b`` cover the same time window (intersection over
    union at least :data:`SAME_WINDOW`): one window, detected under two names."""
    inter = min(a.t_end, b.t_end) - max(a.t_start, b.t_start)
    union = max(a.t_end, b.t_end) - min(a.t_start, b.t_start)
    return union > 0 and inter / union >= SAME_WINDOW


def also_detected(r, st) -> list[str]:
    """The other event names under which ``st``'s window was detected in log ``r``."""
    return list(dict.fromkeys(
        s.event.label for s in r.event_stats
        if s.event.kind != st.event.kind and same_window(s.event, st.event)))


def _input_records(logs: Sequence[Log]) -> list[dict[str, Any]]:
    from clutchcal.calibration.provenance import input_record

    # a spilled log (report.spill) carries its record, made where it was read
    return [getattr(lg, "record", None) or input_record(lg) for lg in logs]


def _sensor_fit(data: ReportData, notes: list[str]):
    """The J_s fit over the logs with a flywheel sensor: ``(fit, inertia, origin)``."""
    logs = [r.log for r in data.logs if "flywheel_torque_raw" in r.log]
    if not logs:
        return None, None, None
    from clutchcal.calibration.sensor import fit_sensor_inertia, identify_keywords

    try:
        fit = fit_sensor_inertia(logs, **identify_keywords(data.params))
    except ClutchcalError as e:
        notes.append(f"sensor-inertia figure left out: {e.what}")
        return None, None, None
    cal = data.calibration
    if cal is not None and getattr(cal, "sensor_inertia", None) is not None:
        return fit, float(cal.sensor_inertia), "value from the calibration file"
    if not fit.success:
        notes.append(f"sensor-inertia fit did not succeed: {fit.message}")
    return fit, float(fit.value), "fitted on these logs"


def calibration_run(data: ReportData, notes: list[str]):
    """:func:`clutchcal.calibration.run.calibrate` over the report's logs, as
    ``clutchcal calibrate`` runs it (no gain tuning), or None (with a note) when
    nothing could be calibrated."""
    from clutchcal.calibration.run import calibrate

    try:
        return calibrate([r.log for r in data.logs], data.params)
    except ClutchcalError as e:
        notes.append("calibration table left out: nothing `clutchcal calibrate` fits "
                     "could be fitted on these logs (" + e.what.split(";")[0].split(
                         ": ", 1)[-1] + "; `clutchcal calibrate` names every reason)")
        return None


def build_report(logs: Sequence[Log], params: Params, calibration=None, *,
                 inputs: dict[str, str | None] | None = None, command: str = "",
                 max_event_figures: int = MAX_EVENT_FIGURES,
                 formats: Sequence[str] = ("png", "svg"), kalman: bool | None = None,
                 progress: Callable[[str], None] | None = None) -> Report:
    """Analyse ``logs`` and render every output of ``clutchcal report``.

    Parameters
    ----------
    logs : the logs (canonical signals), or their
        :func:`~clutchcal.report.compute.analyse_log` results computed elsewhere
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
    # e.g. "calibration: observer gains tuned on ground truth (simulation only)"
    notes += [n for n in getattr(calibration, "notes", ()) if n not in notes]
    files: dict[str, bytes] = {}
    records = _input_records([r.log for r in data.logs])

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
        also = also_detected(r, st)
        if also:
            cap += f" The same window was also detected as: {', '.join(also)}."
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
    from clutchcal.evaluation.health import CI_NOT_LEARNT, ci_learnt

    if any(ci_learnt(r.estimates.torque_constant_source) for r in data.logs):
        figs.append(("calibration", "torque-constant",
                     "Engine torque constant C_i learnt by eq. (27) during idle charging.",
                     lambda: plots.torque_constant_figure(data)))
    else:
        notes.append(f"{CI_NOT_LEARNT}: no torque-constant figure")
    # what `clutchcal calibrate` finds on these logs, run as it runs (the table, and
    # the identification figures drawn from the same fits: the same numbers)
    run = calibration_run(data, notes)
    from clutchcal.report.plots import identification as plots_ident    # drive shaft, J_v, wheel-speed timing
    if run is not None and run.identification is not None:
        figs += [("calibration", stem, cap, fn) for stem, cap, fn in
                 plots_ident.identification_figures([r.log for r in data.logs], data.params,
                                                    ident=run.identification)]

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

    files["index.html"] = page(data, rendered, records, inputs or {}, command, notes,
                                formats, calibration_summary=None if run is None
                                else run.summary()).encode()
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
    """Write the report's files under ``path`` (:func:`write_files`)."""
    return write_files(report.files, path, force=force)


def write_files(files: dict[str, bytes], path: str | Path, *, force: bool = False) -> Path:
    """Write a report's files (name -> bytes) under ``path`` (see :func:`prepare_dir`);
    each file is written atomically, ``index.html`` last. Then the files of an earlier
    report that this one does not have (:func:`stale_files`) are deleted, so the
    directory holds one report; nothing else in it is touched."""
    p = prepare_dir(path, force=force)
    names = sorted(files, key=lambda n: (n == "index.html", n))
    for name in names:
        target = p / name
        target.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(target, files[name], force=True)
    for f in stale_files(p, files):
        try:
            f.unlink()
        except FileNotFoundError:  # pragma: no cover - raced away
            pass
        except OSError as e:
            raise ClutchcalError(f"cannot delete a file of the earlier report: "
                                 f"{e.strerror}", path=f) from None
    return p
