"""``clutchcal channels``: what a log holds and, with a map, what resolves."""

from __future__ import annotations

import click

from clutchcal.cli.common import dbc_option, examples, map_option, quiet_option


@click.command(short_help="List a log's signals: units, rates, span, coverage.",
               epilog=examples(
                   "clutchcal channels sample_logs/paper.mf4",
                   "clutchcal channels drive.log --dbc vehicle.dbc",
                   "clutchcal channels drive.log --dbc vehicle.dbc --map map.toml"))
@click.argument("log", type=click.Path())
@map_option
@dbc_option
@quiet_option
def channels(log: str, map_path: str | None, dbc_paths: tuple[str, ...]) -> None:
    """List the signals of LOG: units, sample rates, time span and coverage.

    With --map, also which canonical signals the map resolves and which of the
    sources it names are missing.
    """
    from clutchcal.ingest import read_sources
    from clutchcal.ingest.channel_map import read_channel_map
    from clutchcal.ingest.summary import format_summary, summarize

    from clutchcal.errors import ChannelMapError

    cmap = read_channel_map(map_path) if map_path else None
    sources = read_sources(log, dbc=dbc_paths)
    summary = summarize(sources, cmap)
    click.echo(format_summary(summary, with_map=cmap is not None))
    if summary.unit_errors:  # estimate would refuse these: so does channels
        canon, what = next(iter(summary.unit_errors.items()))
        raise ChannelMapError(what, path=map_path or log,
                              hint="give the unit of the source (or an expr that "
                              "converts it), as estimate needs")
