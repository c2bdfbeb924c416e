"""What every command shares: options and their environment variables, the store, the
consoles, and the exit codes errors map to (docs/design.md section 8)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from rich.console import Console
from rich.markup import escape
from sqlalchemy.engine import make_url

from turncal.drivers.can_bus import CanUrlError
from turncal.drivers.chamber import ChamberError
from turncal.drivers.imu import ImuError
from turncal.drivers.link import LinkError
from turncal.drivers.modbus_client import ModbusError
from turncal.drivers.turntable import TurntableError
from turncal.service.calibration.records import SolverMode
from turncal.service.calibration.solver import SolverError
from turncal.service.calibration.thermal_model import ThermalModelError
from turncal.service.plans.acceptance import PlanRefused
from turncal.service.plans.design import NoiseSpecError
from turncal.service.plans.parts import PartError
from turncal.service.plans.profiles import ProfileError
from turncal.service.plans.station_file import StationConfigError
from turncal.service.station.connections import DriverConfigError
from turncal.service.station.runner import RunError
from turncal.service.station.unit_compensation import CompensationRefused
from turncal.service.store import Store, StoreError

PASSED = 0
FAILED = 1
USAGE = 2
FAULT = 3

EXIT_CODES = "\n".join(
    (
        "Exit codes:",
        "0  every unit passed (or no part was given)",
        "1  a unit or slot failed (profile check: the plan is rejected)",
        "2  usage or configuration error",
        "3  hardware or runtime fault",
    )
)

console = Console()
err_console = Console(stderr=True)


class UsageError(ValueError):
    """Options that do not go together, or a value that cannot be read."""


ERROR_CODES: tuple[tuple[tuple[type[Exception], ...], int], ...] = (
    (
        (
            UsageError,
            StationConfigError,
            ProfileError,
            PartError,
            PlanRefused,
            NoiseSpecError,
            DriverConfigError,
            CanUrlError,
            StoreError,
            CompensationRefused,
        ),
        USAGE,
    ),
    ((SolverError, ThermalModelError), FAILED),
    ((RunError, ImuError, TurntableError, ChamberError, LinkError, ModbusError, OSError), FAULT),
)
KNOWN_ERRORS = tuple(kind for kinds, _ in ERROR_CODES for kind in kinds)

DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        envvar="TURNCAL_DB",
        help="SQLite path or database URL (default $XDG_DATA_HOME/turncal/turncal.sqlite).",
    ),
]
ConfigOption = Annotated[
    Path | None, typer.Option("--config", envvar="TURNCAL_CONFIG", help="Station TOML.")
]
ModeOption = Annotated[
    SolverMode | None,
    typer.Option(
        "--mode",
        help="Solver mode: windows (means, the paper's) or samples (every sample); "
        "default the station file's \\[solver] mode.",
    ),
]
JsonOption = Annotated[
    Path | None, typer.Option("--json", metavar="OUT", help="Write the result here (- stdout).")
]

NO_STATION = (
    "no station file: give --config FILE or set TURNCAL_CONFIG; --sim runs on the simulated bench"
)


def fail(message: str, code: int) -> NoReturn:
    """One line on stderr, then leave with ``code``."""
    err_console.print(f"[red]error:[/red] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def exit_code(error: Exception) -> int:
    """The exit code of a known error."""
    return next(code for kinds, code in ERROR_CODES if isinstance(error, kinds))


@contextmanager
def exit_codes() -> Iterator[None]:
    """A command's body: a known error becomes one line on stderr and its exit code."""
    try:
        yield
    except KNOWN_ERRORS as error:
        fail(str(error) or type(error).__name__, exit_code(error))


def results_console(json_out: Path | None) -> Console:
    """Where human-readable results go: stdout, unless the ``--json`` result takes it."""
    return err_console if json_out == Path("-") else console


def station_file(
    config: Path | None,
    sim: bool,
    speed: float | None = None,
    overrides: bool = False,
) -> Path | None:
    """The station file, or None for the simulated bench (``--sim``); refuses neither and both.

    ``speed`` is for the simulated bench only, ``DRIVER+URL`` overrides for a station file only.
    """
    if sim and config is not None:
        raise UsageError(
            f"--sim and a station file ({config}, from --config or TURNCAL_CONFIG) "
            "exclude each other"
        )
    if not sim and config is None:
        raise UsageError(NO_STATION)
    if sim and overrides:
        raise UsageError("--turntable and --imu override a station file: not with --sim")
    if not sim and speed is not None:
        raise UsageError("--speed: only for the simulated bench (--sim)")
    return config


def default_db() -> Path:
    """``$XDG_DATA_HOME/turncal/turncal.sqlite`` (``~/.local/share`` when unset)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "turncal" / "turncal.sqlite"


@contextmanager
def opened_store(db: str | None, existing: bool = False) -> Iterator[tuple[Store, Path | None]]:
    """The store and the folder for raw-sample files (None for a database URL).

    With ``existing``, for commands that only read or amend what is there, a
    database file that does not exist is an error, not a new empty database.
    """
    target = db or str(default_db())
    if existing and not _database_file(target).exists():
        raise UsageError(f"no database at {target} (give --db, or run a calibration first)")
    store = Store.open(target)
    raw_dir = None if "://" in target else Path(target).resolve().parent / "raw"
    try:
        yield store, raw_dir
    finally:
        store.close()


def _database_file(target: str) -> Path:
    """The SQLite file a path or a ``sqlite:///`` URL names (a server URL: the current
    folder, which exists, since only files can be missing)."""
    if "://" not in target:
        return Path(target)
    url = make_url(target)
    return Path(url.database) if url.get_backend_name() == "sqlite" and url.database else Path()
