"""``clutchcal estimate``: run the estimators of §3 and print the RMS table."""

from __future__ import annotations

from pathlib import Path

import click

from clutchcal.cli.common import (LazyHelpOption, builtin_log, calibration_option,
                                  dbc_option, examples, force_option, load_params_option,
                                  logs_argument, map_option, note, params_option,
                                  progress_bar, progress_enabled, quiet_option, rate_option,
                                  scheduler_option, warn, workers_option)
from clutchcal.errors import ClutchcalError


_FRAME_SUFFIXES = (".csv", ".parquet", ".pq")


def _check_frame_path(path: Path) -> None:
    if path.suffix.lower() not in _FRAME_SUFFIXES:
        raise ClutchcalError("unsupported output format", path=path, hint="use .csv or .parquet")


#: Rows written per step of the progress bar.
_CHUNK_ROWS = 200_000
#: Above this estimated size an output is announced with a warning [bytes].
LARGE_OUTPUT = 256 * 2**20


def _write_frame(df, path: Path, force: bool) -> None:
    from clutchcal.outputs import write_atomic

    csv = path.suffix.lower() == ".csv"
    if not progress_enabled():
        if csv:
            write_atomic(path, lambda t: df.to_csv(t, index=False, float_format="%.9g"),
                         force=force)
        else:
            write_atomic(path, lambda t: df.to_parquet(t, index=False), force=force)
        return
    # on a terminal: the same bytes for a CSV, written in chunks under a progress bar
    with progress_bar(f"writing {path.name}", total=len(df), unit="row",
                      unit_scale=True) as bar:
        def write(t):
            if not csv:
                df.to_parquet(t, index=False)
                bar.update(len(df))
                return
            with open(t, "w", newline="") as f:
                for a in range(0, max(len(df), 1), _CHUNK_ROWS):
                    part = df.iloc[a:a + _CHUNK_ROWS]
                    part.to_csv(f, index=False, header=a == 0, float_format="%.9g")
                    bar.update(len(part))

        write_atomic(path, write, force=force)


def _only_names() -> str:
    from clutchcal.estimators import ESTIMATORS
    from clutchcal.estimators.available import KALMAN_ROWS

    return ", ".join(ESTIMATORS + KALMAN_ROWS)


@click.command(short_help="Run the paper's estimators over logs; RMS table, CSV.",
               epilog=examples(
                   "clutchcal estimate -o est.csv                  (built-in scenario)",
                   "clutchcal estimate run.mf4 --map map.toml -o est.parquet --metrics m.json",
                   "clutchcal estimate logs/*.csv --calibration cal.toml -o est.csv",
                   "clutchcal estimate truck.log --dbc j1939.dbc --map truck.toml "
                   "--only forward -o fwd.csv"))
@logs_argument
@params_option
@calibration_option
@map_option
@dbc_option
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Estimates (.csv or .parquet): time and one column per estimate.")
@click.option("--metrics", "metrics_path", type=click.Path(dir_okay=False),
              help="Write the RMS table as JSON (needs a reference torque in the log): "
              "the one log's figures or, for several, pooled, with a \"logs\" list of "
              "each log's.")
@click.option("--only", cls=LazyHelpOption, help_fill=_only_names, metavar="NAMES",
              help="Comma-separated estimators to run ({}); a signal they need that the "
              "log lacks is then an error. Default: every estimator the log allows, the "
              "others listed with the reason.")
@click.option("--offline", is_flag=True,
              help="Zero-phase (non-causal) derivatives in the reverse path.")
@rate_option
@workers_option
@scheduler_option
@quiet_option
@force_option
def estimate(logs, params_path, calibration_path, map_path, dbc_paths, output, metrics_path,
             only, offline, rate, workers, scheduler, force):
    """Estimate the engine clutch torque of LOG(s) with the paper's estimators.

    With no LOG, runs on the built-in paper scenario. With several LOGs, their
    estimates are written one after the other (column ``log`` tells which). A log
    that lacks the signals of some estimators (an engine-only truck or OBD2 log) gets
    the others, with a note naming what was left out and why.
    """
    import pandas as pd

    from clutchcal.batch import estimate_logs
    from clutchcal.calibration import load_calibration
    from clutchcal.outputs import check_writable, write_text_atomic

    out = Path(output)
    _check_frame_path(out)  # before the work, not after
    check_writable(out, force=force)
    if metrics_path:
        check_writable(metrics_path, force=force)
    params = load_params_option(params_path)
    calibration = load_calibration(calibration_path)
    names = [s.strip() for s in only.split(",") if s.strip()] if only else None
    items = list(logs) or [builtin_log("estimate")]
    results = estimate_logs(items, params=params, calibration=calibration, only=names,
                            offline=offline, channel_map=map_path, dbc=dbc_paths, rate=rate,
                            workers=workers, scheduler=scheduler)
    frames, metrics = [], []
    for res in results:
        for line in res.notes:
            note(f"estimate: {res.source}: {line}")
        df = res.frame
        if len(results) > 1:
            df.insert(0, "log", res.source)
        frames.append(df)
        if res.metrics is not None:
            metrics.append(res.metrics)
            click.echo(f"{res.source} (C_i = {res.torque_constant:.4f}: "
                       f"{res.torque_constant_source}; derivatives {res.derivative})")
            click.echo(res.metrics.table())
    frame = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    size = frame.shape[0] * frame.shape[1] * (14 if out.suffix.lower() == ".csv" else 8)
    if size > LARGE_OUTPUT:
        warn(f"{out}: writing {frame.shape[0]} rows x {frame.shape[1]} columns, about "
             f"{size / 2**20:.0f} MB" + (f" (--rate {rate:g} Hz)" if rate else ""))
    _write_frame(frame, out, force)
    note(f"wrote {out}")
    if metrics_path:
        if not metrics:
            raise ClutchcalError("no reference torque in the log, no metrics", path=metrics_path,
                                 hint="metrics need clutch_torque_true or flywheel_torque_raw")
        import json

        from clutchcal.metrics import metrics_document

        doc = metrics_document([(r.source, r.metrics.to_dict(), r.notes) for r in results
                                if r.metrics is not None])
        text = json.dumps(doc, indent=2) + "\n"
        write_text_atomic(metrics_path, text, force=force)
        note(f"wrote {metrics_path}")
