"""``turncal``: the command line (contract in docs/design.md section 8), assembled.

``common`` holds the options, the store opener and the exit codes; ``output`` the
tables and the ``--json`` document; the commands are grouped by job in
``calibrate``, ``records`` and ``services``.
"""

from __future__ import annotations

from importlib.metadata import version
from typing import Annotated

import typer

from turncal.service.cli import calibrate, records, services, write
from turncal.service.cli.common import EXIT_CODES

app = typer.Typer(
    help="Turntable automation and data acquisition for MEMS IMU calibration.",
    epilog=EXIT_CODES,
    no_args_is_help=True,
)


def print_version(wanted: bool) -> None:
    """``--version``: the installed distribution's version, then leave."""
    if wanted:
        print(f"turncal {version('turncal')}")
        raise typer.Exit()


@app.callback()
def turncal(
    show_version: Annotated[
        bool,
        typer.Option(
            "--version", callback=print_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Turntable automation and data acquisition for MEMS IMU calibration."""


app.command()(calibrate.demo)
app.add_typer(calibrate.profile_app, name="profile")
app.add_typer(calibrate.parts_app, name="parts")
app.command()(services.sim)
app.command()(calibrate.run)
app.command()(services.serve)
app.command()(calibrate.solve)
app.command()(records.units)
app.command()(records.show)
app.command()(records.thermal)
app.command()(records.export)
app.command()(write.write)
app.command()(records.report)
app.add_typer(records.keys_app, name="keys")

__all__ = ["app"]
