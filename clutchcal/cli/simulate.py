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
              help="Output log; the format follows the extension (.csv, .parquet, ...).")
@force_option
def simulate(scenario: str, seed: int, rate: float, output: str, force: bool) -> None:
    """Simulate a scenario and write the sensor log with its ground truth."""
    from clutchcal.sim import simulate as run
    from clutchcal.ingest.writers import write_log

    log = run(scenario, seed=seed, rate=rate)
    path = write_log(log, output, force=force)
    note(f"wrote {path}: {log.describe()}")
