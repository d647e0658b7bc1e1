"""``clutchcal simulate``: run a scenario on the built-in hybrid driveline."""

from __future__ import annotations

import click

from clutchcal.cli.common import (LazyChoice, examples, force_option, note, progress_bar,
                                  quiet_option)


def _scenarios():
    from clutchcal.sim.scenarios import SCENARIOS

    return SCENARIOS


@click.command(short_help="Simulate a scenario and write its log with ground truth.",
               epilog=examples(
                   "clutchcal simulate -o paper.csv",
                   "clutchcal simulate --scenario proving-ground --seed 2 -o pg.mf4",
                   "clutchcal simulate --rate 50 --mcap-encoding protobuf -o paper.mcap"))
@click.option("--scenario", default="paper", show_default=True,
              type=LazyChoice(_scenarios, "scenario"),
              help="Scenario: paper (§4.1, Fig. 3) or proving-ground (§5, Figs 7-12).")
@click.option("--seed", default=1, show_default=True, type=int, help="Sensor-noise seed.")
@click.option("--rate", default=100.0, show_default=True,
              type=click.FloatRange(0, 1000, min_open=True),
              help="Logging rate [Hz], at most the plant's 1 kHz.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Output log; the format follows the extension: .csv, .parquet, .mcap, "
              ".log (candump), .asc, .blf, .trc, .mf4.")
@click.option("--mcap-encoding", type=click.Choice(["json", "protobuf", "ros2"]),
              default=None, help="Message encoding of an .mcap output (default json).")
@click.option("--plant", "plant_path", type=click.Path(dir_okay=False),
              help="TOML with [plant] and [errors] keys that change the simulated vehicle "
              "(see clutchcal/sim/truth.py); default: the built-in one.")
@quiet_option
@force_option
def simulate(scenario: str, seed: int, rate: float, output: str, mcap_encoding: str | None,
             plant_path: str | None, force: bool) -> None:
    """Simulate a scenario and write the sensor log with its ground truth.

    The plant integrates at 1 kHz (15-20 s for the paper scenario, a progress bar on
    a terminal); the seed draws only the sensor noise.
    """
    from clutchcal.ingest.writers import check_log_path, write_log
    from clutchcal.outputs import check_writable
    from clutchcal.sim import MODEL_ERRORS, TRUE_VEHICLE
    from clutchcal.sim import simulate as run
    from clutchcal.sim.plant import INTEGRATION_PROGRESS
    from clutchcal.sim.scenarios import get_scenario
    from clutchcal.sim.truth import load_plant

    truth, errors = load_plant(plant_path) if plant_path else (TRUE_VEHICLE, MODEL_ERRORS)
    check_writable(output, force=force)  # fail before the work, not after
    check_log_path(output, mcap_encoding)
    with progress_bar(f"simulating {scenario}", unit="s",
                      total=get_scenario(scenario).duration,
                      bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} "
                      "s simulated [{elapsed}<{remaining}]") as bar:
        def hook(t: float, duration: float) -> None:
            bar.update(t - bar.n)

        token = INTEGRATION_PROGRESS.set(hook)
        try:
            log = run(scenario, seed=seed, rate=rate, truth=truth, errors=errors)
        finally:
            INTEGRATION_PROGRESS.reset(token)
        bar.set_description_str(f"writing {output}")
        path = write_log(log, output, force=force, encoding=mcap_encoding)
    note(f"wrote {path}: {log.describe()}")
