"""``clutchcal estimate``: run the estimators of §3 and print the RMS table."""

from __future__ import annotations

from pathlib import Path

import click

from clutchcal.cli.common import (builtin_log, dbc_option, force_option, load_params_option,
                                  logs_argument, map_option, note, params_option, rate_option,
                                  scheduler_option, workers_option)
from clutchcal.errors import ClutchcalError


_FRAME_SUFFIXES = (".csv", ".parquet", ".pq")


def _check_frame_path(path: Path) -> None:
    if path.suffix.lower() not in _FRAME_SUFFIXES:
        raise ClutchcalError("unsupported output format", path=path, hint="use .csv or .parquet")


@click.command()
@logs_argument
@params_option
@click.option("--calibration", "calibration_path", type=click.Path(dir_okay=False),
              help="Calibration file (TOML) from `clutchcal calibrate`.")
@map_option
@dbc_option
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Estimates (.csv or .parquet): time and one column per estimate.")
@click.option("--metrics", "metrics_path", type=click.Path(dir_okay=False),
              help="Write the RMS table as JSON (needs a reference torque in the log).")
@click.option("--only", help="Comma-separated estimators to run, e.g. forward,combined.")
@click.option("--offline", is_flag=True,
              help="Zero-phase (non-causal) derivatives in the reverse path.")
@rate_option
@workers_option
@scheduler_option
@force_option
def estimate(logs, params_path, calibration_path, map_path, dbc_paths, output, metrics_path,
             only, offline, rate, workers, scheduler, force):
    """Estimate the engine clutch torque of LOG(s) with the paper's estimators.

    With no LOG, runs on the built-in paper scenario. With several LOGs, their
    estimates are written one after the other (column ``log`` tells which).
    """
    from clutchcal.batch import estimate_logs
    from clutchcal.calibration import load_calibration
    from clutchcal.outputs import check_writable, write_columns, write_text_atomic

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
    metrics = []
    for res in results:
        for line in res.notes:
            note(f"estimate: {res.source}: {line}")
        if res.metrics is not None:
            metrics.append(res.metrics)
            click.echo(f"{res.source} (C_i = {res.torque_constant:.4f}: "
                       f"{res.torque_constant_source}; derivatives {res.derivative})")
            click.echo(res.metrics.table())
    # several logs: a first column `log` (as pandas.concat of the frames would give)
    write_columns(out, [(r.source, r.columns) for r in results], force=force)
    note(f"wrote {out}")
    if metrics_path:
        if not metrics:
            raise ClutchcalError("no reference torque in the log, no metrics", path=metrics_path,
                                 hint="metrics need clutch_torque_true or flywheel_torque_raw")
        if len(metrics) == 1:
            text = metrics[0].to_json()
        else:  # one entry per log, named
            import json

            from clutchcal.metrics import json_safe

            text = json.dumps([{"log": r.source, **json_safe(r.metrics.to_dict())}
                               for r in results if r.metrics is not None], indent=2) + "\n"
        write_text_atomic(metrics_path, text, force=force)
        note(f"wrote {metrics_path}")
