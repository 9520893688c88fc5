"""The ``lapkit`` command line: a thin layer over the library.

Every command turns a :class:`~lapkit.errors.LapkitError` into one line on stderr and exit
code 2; tracebacks are for bugs only.
"""

from __future__ import annotations

import sys

import typer

from lapkit import __version__
from lapkit.cli import _threads  # noqa: F401  (before anything imports numpy)
from lapkit.cli.calibrate_cmd import calibrate
from lapkit.cli.ingest_cmd import info, ingest
from lapkit.cli.reference_cmd import reference
from lapkit.cli.replay_cmd import replay
from lapkit.cli.report_cmd import report
from lapkit.cli.reproduce_cmd import reproduce
from lapkit.cli.simulate_cmd import simulate
from lapkit.cli.sweep_cmd import sweep
from lapkit.cli.track_cmd import app as track_app
from lapkit.cli.vehicle_cmd import app as vehicle_app
from lapkit.errors import LapkitError

app = typer.Typer(
    name="lapkit",
    help="Offline reproduction of an adaptive NMPC + UKF friction estimator for cars driven at "
    "the limits of handling: tracks, vehicle model, minimum-time references, a closed-loop "
    "simulator that writes real-format logs, and their ingestion into session tables.",
    no_args_is_help=True,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(track_app, name="track")
app.add_typer(vehicle_app, name="vehicle")
app.command("reference")(reference)
app.command("ingest")(ingest)
app.command("info")(info)
app.command("simulate")(simulate)
app.command("replay")(replay)
app.command("report")(report)
app.command("calibrate")(calibrate)
app.command("reproduce")(reproduce)
app.command("sweep")(sweep)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"lapkit {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """lapkit command line."""


def main() -> None:
    """Console-script entry point: user mistakes become one line on stderr and exit 2."""
    try:
        app()
    except LapkitError as err:
        typer.secho(f"error: {err}", fg=typer.colors.RED, err=True)
        sys.exit(2)
