"""``clutchcal calibrate``: sensor inertia, torque constant, the vehicle's drive shaft,
inertia, road load and wheel-speed timing, and observer gains."""

from __future__ import annotations

import click

from clutchcal.cli.common import (canonical_command, dbc_option, force_option, load_inputs, load_params_option,
                                  logs_argument, map_option, note, params_option,
                                  rate_option, scheduler_option, workers_option)

REFERENCES = ("auto", "clutch_torque_true", "flywheel", "smoother")


@click.command()
@logs_argument
@params_option
@map_option
@dbc_option
@click.option("--tune-gains", is_flag=True,
              help="Also tune the observer gains by least squares against the reference.")
@click.option("--holdout", default=0, show_default=True, type=click.IntRange(min=0),
              help="With --tune-gains: hold the last K logs out of the fit and report "
              "their RMS.")
@click.option("--reference", type=click.Choice(REFERENCES), default="auto",
              show_default=True,
              help="Torque the gains are fitted to: auto (ground truth if logged, else the "
              "calibrated flywheel sensor), clutch_torque_true, flywheel, smoother.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Calibration file to write (TOML).")
@rate_option
@workers_option
@scheduler_option
@force_option
def calibrate(logs, params_path, map_path, dbc_paths, tune_gains, holdout, reference,
              output, rate, workers, scheduler, force) -> None:
    """Calibrate the torque-sensor inertia (§5.2), the engine torque constant C_i
    (§3.3), identify the drive-shaft stiffness and damping (eq. 12), the vehicle's
    equivalent inertia and road load and the wheel-speed update period and latency
    (what the logs allow; the rest is reported as not identifiable) and, with
    --tune-gains, the observer gains, and write CAL.toml."""
    from clutchcal.calibration.file import write_calibration
    from clutchcal.calibration.provenance import build_provenance
    from clutchcal.calibration.run import calibrate as run
    from clutchcal.outputs import check_writable

    check_writable(output, force=force)
    params = load_params_option(params_path)
    inputs = load_inputs(logs, map_path=map_path, dbc_paths=dbc_paths, params=params,
                         command="calibrate", rate=rate, workers=workers, scheduler=scheduler)
    result = run(inputs, params, tune_gains=tune_gains, holdout=holdout, reference=reference)
    for what, why in result.skipped:
        note(f"Warning: {what}: {why}")
    settings = {"tune_gains": bool(tune_gains), "holdout": int(holdout),
                "reference": reference}
    if result.gains is not None:
        settings["reference_used"] = result.gains.reference
    files = [("params", params_path)] if params_path else []
    files += [("channel_map", map_path)] if map_path else []
    files += [("dbc", d) for d in dbc_paths]
    prov = build_provenance(inputs, params, settings=settings, files=files,
                            command=canonical_command("calibrate", logs, [
                                ("--params", params_path), ("--map", map_path),
                                ("--dbc", dbc_paths), ("--tune-gains", tune_gains),
                                ("--holdout", holdout or None),
                                ("--reference", None if reference == "auto" else reference),
                                ("--rate", rate)]))
    path = write_calibration(result.calibration(prov), output, force=force)
    click.echo(result.summary())
    note(f"wrote {path}")
