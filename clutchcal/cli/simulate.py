"""``clutchcal simulate``: run a scenario on the built-in hybrid driveline."""

from __future__ import annotations

import click

from clutchcal.cli.common import force_option, note


@click.command()
@click.option("--scenario", default="paper", show_default=True,
              help="Scenario: paper (§4.1, Fig. 3) or proving-ground (§5, Figs 7-12).")
@click.option("--seed", default=1, show_default=True, type=int, help="Sensor-noise seed.")
@click.option("--rate", default=100.0, show_default=True, type=float,
              help="Logging rate [Hz] (the plant integrates at 1 kHz).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Output log; the format follows the extension: .csv, .parquet, .mcap, "
              ".log (candump), .asc, .blf, .trc, .mf4.")
@click.option("--mcap-encoding", type=click.Choice(["json", "protobuf", "ros2"]),
              default=None, help="Message encoding of an .mcap output (default json).")
@click.option("--plant", "plant_path", type=click.Path(dir_okay=False),
              help="TOML with [plant] and [errors] keys that change the simulated vehicle "
              "(see clutchcal/sim/truth.py); default: the built-in one.")
@force_option
def simulate(scenario: str, seed: int, rate: float, output: str, mcap_encoding: str | None,
             plant_path: str | None, force: bool) -> None:
    """Simulate a scenario and write the sensor log with its ground truth."""
    from clutchcal.ingest.writers import check_log_path, write_log
    from clutchcal.outputs import check_writable
    from clutchcal.sim import MODEL_ERRORS, TRUE_VEHICLE
    from clutchcal.sim import simulate as run
    from clutchcal.sim.truth import load_plant

    truth, errors = load_plant(plant_path) if plant_path else (TRUE_VEHICLE, MODEL_ERRORS)
    check_writable(output, force=force)  # fail before the work, not after
    check_log_path(output, mcap_encoding)
    log = run(scenario, seed=seed, rate=rate, truth=truth, errors=errors)
    path = write_log(log, output, force=force, encoding=mcap_encoding)
    note(f"wrote {path}: {log.describe()}")
