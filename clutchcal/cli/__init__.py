"""The ``clutchcal`` command line: a thin click layer over the library.

Each command lives in its own module and calls one library function. Library errors
(:class:`~clutchcal.errors.ClutchcalError`) become one line on stderr,
``Error: <file>: <what> (<hint>)``, and exit status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import sys
import warnings

import click

from clutchcal.errors import ClutchcalError


class _Group(click.Group):
    """Maps library errors to one stderr line and exit status 2."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ClutchcalError as e:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"Error: {e.line()}", err=True)
            ctx.exit(2)
        except click.BadParameter as e:   # a bad option value: one line too
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"Error: {e.format_message()}", err=True)
            ctx.exit(2)


def _print_version(ctx: click.Context, param, value: bool) -> None:
    """``--version``, as click's own option prints it; the version is looked up only
    here (importlib.metadata is slow to import)."""
    if not value or ctx.resilient_parsing:
        return
    from clutchcal import __version__

    click.echo(f"clutchcal, version {__version__}")
    ctx.exit()


def _show_warning(message, category, filename, lineno, file=None, line=None):
    click.echo(f"Warning: {message}", err=True)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True,
              callback=_print_version, help="Show the version and exit.")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """Estimate and calibrate the engine clutch torque of P2 hybrid vehicles from logs."""
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug
    if not debug:
        warnings.showwarning = _show_warning


def _register() -> None:
    from clutchcal.cli import calibrate, channels, estimate, report, simulate

    for cmd in (simulate.simulate, channels.channels, estimate.estimate,
                calibrate.calibrate, report.report):
        main.add_command(cmd)


_register()

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
