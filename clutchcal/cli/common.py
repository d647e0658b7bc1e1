"""Options and helpers shared by the commands."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from clutchcal.params import Params, load_params

force_option = click.option("--force", is_flag=True, help="Overwrite existing outputs.")
params_option = click.option(
    "--params", "params_path", type=click.Path(dir_okay=False),
    help="Vehicle parameter file (TOML); default: the built-in simulated vehicle.")
map_option = click.option("--map", "map_path", type=click.Path(dir_okay=False),
                          help="Channel map (TOML): the log's names -> canonical signals.")
dbc_option = click.option("--dbc", "dbc_paths", multiple=True, type=click.Path(dir_okay=False),
                          help="DBC file for CAN logs (repeatable).")
logs_argument = click.argument("logs", nargs=-1, type=click.Path())


def load_params_option(path: str | None) -> Params:
    """The parameter file named on the command line, or the built-in default."""
    return load_params(Path(path) if path else None)


def note(message: str) -> None:
    """A line of information on stderr."""
    click.echo(message, err=True)


def progress_enabled() -> bool:
    """Show progress only when stderr is a terminal."""
    return sys.stderr.isatty()
