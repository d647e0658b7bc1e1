"""Options and helpers shared by the commands."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from clutchcal.params import Params, load_params

force_option = click.option("--force", is_flag=True, help="Overwrite existing outputs.")
params_option = click.option(
    "--params", "params_path", type=click.Path(dir_okay=False),
    help="Vehicle parameter file (TOML) for every log; default: each log's own "
    "params.toml beside it (the fleet layout), else the built-in simulated vehicle.")
map_option = click.option("--map", "map_path", type=click.Path(dir_okay=False),
                          help="Channel map (TOML): the log's names -> canonical signals.")
dbc_option = click.option("--dbc", "dbc_paths", multiple=True, type=click.Path(dir_okay=False),
                          metavar="[BUS=]FILE",
                          help="DBC file for CAN logs (repeatable); BUS=FILE decodes only "
                          "that bus (can0, can1: candump interfaces, ASC/BLF/TRC/MDF4 "
                          "channels), whose sources are then BUS.MESSAGE.SIGNAL.")


def _expand_logs(ctx, param, value):
    from clutchcal.campaign import expand_logs

    return tuple(str(p) for p in expand_logs(value)) if value else ()


logs_argument = click.argument("logs", nargs=-1, type=click.Path(), callback=_expand_logs)
workers_option = click.option(
    "--workers", type=click.IntRange(min=1), default=None,
    help="Process the logs on N local worker processes (default: one after the other).")
scheduler_option = click.option(
    "--scheduler", default=None, metavar="ADDRESS",
    help="Process the logs on a dask.distributed cluster (tcp://host:8786), or 'local' "
    "for a local one with --workers processes; needs clutchcal[cluster].")
rate_option = click.option("--rate", type=float, default=None,
                           help="Resample logs onto this raster [Hz]; default: the fastest "
                           "signal the map uses.")


def load_params_option(path: str | None) -> Params:
    """The parameter file named on the command line, or the built-in default."""
    return load_params(Path(path) if path else None)


def given_params(path: str | None) -> Params | None:
    """The parameter file named on the command line, or None: then each log takes its
    own (:func:`clutchcal.batch.params_of`)."""
    return load_params(Path(path)) if path else None


def canonical_command(command: str, logs, options) -> str:
    """The command line rebuilt in a canonical order: ``clutchcal COMMAND LOG...`` and
    ``options`` as ``(flag, value)`` pairs (None, False and () left out, True a bare
    flag, a sequence repeated). The output and ``--force`` are never in it: they do not
    change what is computed, and the same inputs must give the same bytes wherever they
    are written."""
    from clutchcal.calibration.provenance import command_line

    argv = ["clutchcal", command, *logs]
    for flag, value in options:
        if value is None or value is False or (isinstance(value, tuple) and not value):
            continue
        if value is True:
            argv.append(flag)
        elif isinstance(value, (list, tuple)):
            for v in value:
                argv += [flag, str(v)]
        else:
            argv += [flag, str(value)]
    return command_line(argv)


def input_files(**paths) -> dict[str, str]:
    """``{name: path, name_sha256: hash}`` for each input file given (a tuple of paths
    is numbered when it holds more than one)."""
    from clutchcal.ingest.canonical import file_sha256

    out: dict[str, str] = {}
    for key, value in paths.items():
        items = value if isinstance(value, tuple) else (value,)
        for i, path in enumerate(p for p in items if p):
            name = key if len(items) == 1 else f"{key} {i + 1}"
            if key == "dbc":  # BUS=FILE: the file is hashed
                from clutchcal.ingest.dbc import dbc_file
                out[name], out[f"{name}_sha256"] = str(path), file_sha256(dbc_file(path))
                continue
            out[name], out[f"{name}_sha256"] = str(path), file_sha256(path)
    return out


def note(message: str) -> None:
    """A line of information on stderr."""
    click.echo(message, err=True)


def progress_enabled() -> bool:
    """Show progress only when stderr is a terminal."""
    return sys.stderr.isatty()


def builtin_log(command: str):
    """The built-in paper scenario, simulated (said on stderr)."""
    from clutchcal.sim import simulate

    note(f"{command}: no LOG given, running on the built-in paper scenario "
         "(simulated, seed 1)")
    return simulate("paper", seed=1)


def collect(outcomes, *, total: int) -> tuple[list, list[str]]:
    """The values of a fleet's :class:`~clutchcal.fleet.Outcome` stream and the error
    lines of the logs that failed; each log's warnings are printed as they come. A
    single log that failed, or every log failing, is an error (exit status 2)."""
    good, failed = [], []
    for outcome in outcomes:
        for line in outcome.warnings:
            note(f"Warning: {line}")
        if outcome.ok:
            good.append(outcome.value)
        else:
            failed.append(outcome.error)
    if not good:
        from clutchcal.errors import ClutchcalError

        if total == 1:
            raise ClutchcalError(failed[0])
        raise ClutchcalError(f"every log failed ({len(failed)} of {total})",
                             hint="; ".join(failed)[:300])
    return good, failed


def fleet_exit(command: str, failed: list[str], total: int) -> None:
    """End a command over ``total`` logs of which ``failed`` (their error lines) could
    not be done: each failure on one line of the summary and exit status 1 when some
    failed (the others completed). Every log failing is an error (status 2), raised
    by the command before it writes anything."""
    if not failed:
        return
    note(f"{command}: {len(failed)} of {total} logs failed, the others are done:")
    for line in failed:
        note(f"  Error: {line}")
    click.get_current_context().exit(1)


def load_inputs(logs: tuple[str, ...], *, map_path: str | None, dbc_paths: tuple[str, ...],
                params: Params, command: str, rate: float | None = None,
                workers: int | None = None, scheduler: str | None = None
                ) -> tuple[list, list[str]]:
    """The logs named on the command line, read through the map; with none, the
    built-in paper scenario, simulated on the fly (said on stderr).

    Returns the :class:`~clutchcal.signals.Log` objects that could be read and the
    error lines of those that could not (warnings, e.g. of a damaged log read as far
    as it is good, are printed). A single log that cannot be read is an error.
    """
    if not logs:
        return [builtin_log(command)], []
    from clutchcal.batch import read_logs_guarded

    return collect(read_logs_guarded(list(logs), channel_map=map_path, dbc=dbc_paths,
                                     params=params, rate=rate, workers=workers,
                                     scheduler=scheduler), total=len(logs))
