"""``turncal``: the command line (contract in docs/design.md section 8)."""

from __future__ import annotations

import asyncio
import json
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from sqlalchemy.engine import make_url

from turncal.service.calibration.solver import SolverError
from turncal.service.calibration.units import drift_in_report_units, report_scale, report_value
from turncal.service.plans.design import (
    NoiseSpec,
    NoiseSpecError,
    PlanRefused,
    accept_plan,
    check_plan,
)
from turncal.service.plans.parts import PartError
from turncal.service.plans.profiles import ProfileError
from turncal.service.plans.search_path import SearchPath, load_profile
from turncal.service.plans.station_file import (
    StationConfig,
    StationConfigError,
    default_sim_station,
    load_station,
)
from turncal.service.reports import ReportFormat, report_filename
from turncal.service.sim.demo import run_demo
from turncal.service.sim.simulator import serve_simulator
from turncal.service.station import sequencer
from turncal.service.station.connections import DriverConfigError, apply_overrides, build_drivers
from turncal.service.station.runner import RunContext, RunError, RunResult, execute_run, solve_run
from turncal.service.station.sequencer import RunHooks
from turncal.service.station.simulated_bench import bench_truths
from turncal.service.store import Store, StoreError
from turncal.service.store.keys import Role, issue_key
from turncal.service.store.runs import SlotRequest

app = typer.Typer(help="Turntable automation and data acquisition for MEMS IMU calibration.")
profile_app = typer.Typer(help="Motion profiles.")
app.add_typer(profile_app, name="profile")
console = Console()
errors = Console(stderr=True)

KNOWN_ERRORS = (
    StationConfigError,
    ProfileError,
    PartError,
    PlanRefused,
    StoreError,
    RunError,
    SolverError,
    NoiseSpecError,
    DriverConfigError,
    ValueError,
)

DbOption = Annotated[str | None, typer.Option("--db", help="SQLite path or database URL.")]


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
        fail(f"no database at {target} (give --db, or run a calibration first)")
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


def fail(message: str) -> NoReturn:
    errors.print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(2)


def guarded(action: Callable[[], None]) -> None:
    """Run a command body; known errors become a one-line message and exit code 2."""
    try:
        action()
    except KNOWN_ERRORS as error:
        fail(str(error))


def progress_printer(progress: Progress) -> Callable[[sequencer.Progress], None]:
    task = progress.add_task("starting", total=1.0)

    def update(event: sequencer.Progress) -> None:
        done = (event.step - 1 + event.window_fraction) / event.steps
        label = f"{event.profile} step {event.step}/{event.steps} {event.phase}"
        progress.update(task, completed=done, description=label)

    return update


def progress_bar() -> Progress:
    return Progress(
        TextColumn("{task.description:<40}"), BarColumn(), TimeElapsedColumn(), console=console
    )


def print_units(result: RunResult, truths: dict[int, dict[str, float]] | None) -> None:
    """A table per unit: true value, estimate, 1-sigma, normalised error (report units)."""
    for slot, record in sorted(result.calibrations.items()):
        table = Table(title=f"slot {slot}  serial {record.serial}  v{record.version}")
        for column in ("parameter", "unit", "true", "estimate", "1-sigma", "(est-true)/sigma"):
            table.add_column(column, justify="right")
        for name, value in record.params.items():
            factor, unit = report_scale(name)
            true = truths[slot][name] if truths else None
            cells = [name, unit]
            cells.append("" if true is None else f"{report_value(name, true):.3f}")
            cells += [f"{report_value(name, value.estimate):.3f}", f"{value.sigma * factor:.3f}"]
            cells.append("" if true is None else f"{(value.estimate - true) / value.sigma:+.2f}")
            table.add_row(*cells)
        console.print(table)
        if record.bias_drift:
            drifts = ", ".join(
                f"{name} {drift_in_report_units(name, value.estimate):+.3f}"
                f"±{drift_in_report_units(name, value.sigma):.3f}"
                for name, value in record.bias_drift.items()
            )
            console.print(f"bias drift (mg/h, deg/h per h): {drifts}")
        rms, condition = record.residual_rms, record.condition
        console.print(
            f"residual RMS: accel {rms['accel'] * 1e3 / 9.80665:.4f} mg, "
            f"gyro {rms['gyro'] * 180 / 3.141592653589793 * 3600:.3f} deg/h; "
            f"condition: accel {condition['accel']:.2f}, gyro {condition['gyro']:.2f}"
        )


def result_json(
    result: RunResult, truths: dict[int, dict[str, float]] | None = None
) -> dict[str, Any]:
    """The ``--json`` result format of docs/design.md section 8."""
    units = []
    for slot, record in sorted(result.calibrations.items()):
        params: dict[str, dict[str, float]] = {}
        for name, value in record.params.items():
            entry = {"estimate": value.estimate, "sigma": value.sigma}
            if truths is not None and slot in truths:
                entry["true"] = truths[slot][name]
            params[name] = entry
        units.append(
            {
                "slot": slot,
                "serial": record.serial,
                "lot": result.lots.get(slot, ""),
                "version": record.version,
                "params": params,
                "residual_rms": record.residual_rms,
                "condition": record.condition,
            }
        )
    return {"run_id": result.run_id, "units": units, "wall_s": result.wall_s}


def write_json(path: Path | None, payload: dict[str, Any]) -> None:
    if path is not None:
        path.write_text(json.dumps(payload, indent=2), encoding="utf-8")


def sigma_table(triad: str, sigma: dict[str, float]) -> Table:
    """Predicted 1-sigmas as a matrix: one row per output axis, bias then K columns."""
    bias_unit = report_scale(f"{triad}.b.x")[1]
    table = Table(f"{triad} axis", f"bias ({bias_unit})", *(f"K .{column}" for column in "xyz"))
    table.caption = "K: ppm on the diagonal, mrad off it"
    for row in "xyz":
        cells = [sigma[f"{triad}.b.{row}"], *(sigma[f"{triad}.K.{row}{col}"] for col in "xyz")]
        table.add_row(row, *(f"{value:.4g}" for value in cells))
    return table


@app.command()
def demo(
    speed: Annotated[float, typer.Option(help="Simulated-bench speed-up over real time.")] = 100.0,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the result here.")] = None,
    db: DbOption = None,
) -> None:
    """Calibrate two simulated units with paper-accel-72 and paper-gyro-21."""

    def body() -> None:
        with opened_store(db) as (store, raw_dir), progress_bar() as progress:
            result, truths = asyncio.run(
                run_demo(store, raw_dir, speed, progress_printer(progress))
            )
        print_units(result, truths)
        worst = max(
            abs(v.estimate - truths[slot][name]) / v.sigma
            for slot, record in result.calibrations.items()
            for name, v in record.params.items()
        )
        console.print(
            f"run {result.run_id}: worst |error|/sigma {worst:.2f}; "
            f"wall time {result.wall_s:.1f} s "
            f"for {result.dwell_s:.0f} s of windows ({result.samples} samples)"
        )
        write_json(json_out, result_json(result, truths))
        for lot in sorted(set(result.lots.values())):
            where = f" --db {db}" if db else ""
            command = f"turncal report --lot {lot} --format pdf{where}"
            console.print(f"lot {lot} report: {command}", soft_wrap=True)

    guarded(body)


@profile_app.command("check")
def profile_check(
    profiles: Annotated[list[str], typer.Argument(help="Profile names or YAML files.")],
    imu_noise: Annotated[
        str, typer.Option("--imu-noise", help="e.g. accel_ug=100,gyro_dps=0.005 (per sqrt(Hz)).")
    ] = "",
    config: Annotated[Path | None, typer.Option(help="Station TOML (limits, site).")] = None,
) -> None:
    """Predict rank, condition, parameter sigmas and run time before anything moves."""

    def body() -> None:
        station = load_station(config) if config else default_sim_station()
        plan = [load_profile(name, SearchPath.of(station)) for name in profiles]
        check = check_plan(plan, station, NoiseSpec.parse(imu_noise))
        for triad, design in check.triads.items():
            if design is None:
                console.print(f"{triad}: not calibrated by this plan (no rows)")
                continue
            console.print(
                f"{triad}: {design.rows} windows, rank {design.rank}, "
                f"condition {design.condition:.2f}"
            )
            if design.sigma:
                console.print(sigma_table(triad, design.sigma))
        drift = "modelled" if station.solver.bias_drift else "not modelled"
        minutes = f"{check.total_time_s / 60:.1f} min ({check.dwell_s / 60:.1f} min dwell)"
        console.print(f"total run time {minutes}; bias drift {drift}")
        if check.errors:
            for problem in check.errors:
                errors.print(f"[red]rejected:[/red] {problem}", highlight=False)
            raise typer.Exit(1)

    guarded(body)


def parse_serials(serials: list[str]) -> dict[int, str]:
    parsed: dict[int, str] = {}
    for item in serials:
        slot, _, serial = item.partition("=")
        if not slot.isdigit() or not serial:
            raise ValueError(f"--serial {item!r}: expected SLOT=SERIAL, e.g. 1=0388A1F2")
        if int(slot) in parsed:
            raise ValueError(f"--serial: slot {slot} given twice")
        parsed[int(slot)] = serial
    return parsed


def station_for(config: Path | None, slots: dict[int, str]) -> StationConfig:
    """The station file, or the simulated bench with as many slots as requested."""
    return load_station(config) if config is not None else default_sim_station(max(slots))


@app.command()
def run(
    profile: Annotated[list[str], typer.Option("--profile", help="Profile (repeatable).")],
    serial: Annotated[list[str], typer.Option("--serial", help="SLOT=SERIAL (repeatable).")],
    config: Annotated[Path | None, typer.Option(help="Station TOML.")] = None,
    turntable: Annotated[str | None, typer.Option(help="DRIVER+URL override.")] = None,
    imu: Annotated[list[str] | None, typer.Option(help="SLOT=FORMAT+URL override.")] = None,
    lot: Annotated[str, typer.Option(help="Lot of the units.")] = "",
    part: Annotated[
        str, typer.Option(help="Part number of the units (judged against its limits file).")
    ] = "",
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the result here.")] = None,
    db: DbOption = None,
) -> None:
    """Calibrate the units in the given slots, on the station's table and IMUs."""

    def body() -> None:
        serials = parse_serials(serial)
        station = apply_overrides(station_for(config, serials), turntable, imu or [])
        search = SearchPath.of(station)
        plan = accept_plan([load_profile(name, search) for name in profile], station)
        if part:
            search.part(part)  # an unknown or invalid part file is refused before anything moves
        requests = [SlotRequest(slot, s, lot, part) for slot, s in sorted(serials.items())]
        drivers = build_drivers(station, serials)
        with opened_store(db) as (store, raw_dir), progress_bar() as progress:
            context = RunContext(station, drivers, store, raw_dir, search.judge if part else None)
            hooks = RunHooks(progress=progress_printer(progress))
            result = asyncio.run(execute_run(context, requests, plan, hooks))
            bench = drivers.bench
            truths = None if bench is None else bench_truths(bench, store, result.run_id)
        print_units(result, truths)
        write_json(json_out, result_json(result, truths))

    guarded(body)


@app.command()
def sim(
    config: Annotated[Path, typer.Option(help="Station TOML: ports, formats, site, limits.")],
    speed: Annotated[float | None, typer.Option(help="Speed-up over real time.")] = None,
    pty: Annotated[bool, typer.Option(help="Serve the turntable on a pty too.")] = False,
    truth: Annotated[Path | None, typer.Option(help="Write the units' truth here on exit.")] = None,
) -> None:
    """Serve the simulated bench: ACL turntable and IMUs on TCP, until Ctrl-C.

    The first line printed is JSON: where each device listens, as DRIVER+URL,
    and the serial of each simulated unit.
    """

    def body() -> None:
        station = load_station(config)
        if speed is not None:
            station = station.model_copy(
                update={"sim": station.sim.model_copy(update={"speed": speed})}
            )

        def ready(where: dict[str, Any]) -> None:
            print(json.dumps(where), flush=True)
            for slot, target in where["imu"].items():
                errors.print(f"slot {slot}: {target}  serial {where['serials'][slot]}")
            errors.print(f"turntable: {where['turntable']}  speed {where['speed']:g}x")

        asyncio.run(serve_simulator(station, pty, ready, truth))

    guarded(body)


@app.command()
def solve(run_id: int, db: DbOption = None) -> None:
    """Solve a stored run again: a new calibration version for each of its units."""

    def body() -> None:
        with opened_store(db, existing=True) as (store, _):
            for slot, record in solve_run(store, run_id).items():
                console.print(f"slot {slot}: unit {record.serial} calibration v{record.version}")

    guarded(body)


@app.command()
def units(
    lot: Annotated[str | None, typer.Option(help="Only this lot.")] = None, db: DbOption = None
) -> None:
    """List units with their active calibration version."""

    def body() -> None:
        with opened_store(db, existing=True) as (store, _):
            table = Table("serial", "part", "lot", "active version")
            for unit in store.units(lot):
                history = store.history(unit["serial"])
                active = next(
                    (r.version for r in history if r.id == unit.get("active_calibration_id")), None
                )
                active = active or (store.calibration(unit["serial"]).version if history else None)
                table.add_row(unit["serial"], unit["part"], unit["lot"], str(active or "-"))
            console.print(table)

    guarded(body)


@app.command()
def show(serial: str, db: DbOption = None) -> None:
    """A unit's calibration history (versions, runs, the active one)."""

    def body() -> None:
        with opened_store(db, existing=True) as (store, _):
            history = store.history(serial)
            if not history:
                raise StoreError(f"unit {serial} has no calibration")
            active = store.active_version(serial)  # None when every version failed or was revoked
            table = Table(
                "version", "run", "created", "solver", "profile hash", "verdict", "active"
            )
            table.title = f"unit {serial}"
            verdicts = {True: "passed", False: "failed", None: "-"}
            for record in history:
                table.add_row(
                    str(record.version),
                    str(record.run_id),
                    record.created_at,
                    record.solver_version,
                    record.profile_hash[:12],
                    verdicts[record.passed],
                    "*" if record.version == active else "",
                )
            console.print(table)

    guarded(body)


keys_app = typer.Typer(help="API keys of the station service.")
app.add_typer(keys_app, name="keys")


@app.command()
def serve(
    config: Annotated[
        Path | None, typer.Option(help="Station TOML; without it, the simulated bench.")
    ] = None,
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on; 0 takes a free one.")] = 8000,
    speed: Annotated[
        float | None, typer.Option(help="Simulated-bench speed-up (default 100; no --config).")
    ] = None,
    turntable: Annotated[str | None, typer.Option(help="DRIVER+URL override.")] = None,
    imu: Annotated[list[str] | None, typer.Option(help="SLOT=FORMAT+URL override.")] = None,
    db: DbOption = None,
) -> None:
    """Serve the REST API (OpenAPI at /docs) until SIGTERM or Ctrl-C.

    The first line printed is JSON: the service's url, the station name and the
    runs found interrupted at start-up.
    """

    # Imported here: the web stack stays out of the other commands (``turncal sim`` above all).
    from turncal.service.serve import ServeError
    from turncal.service.serve import serve as serve_station

    def body() -> None:
        with opened_store(db) as (store, raw_dir):
            try:
                serve_station(store, raw_dir, config, host, port, speed, turntable, imu or [])
            except ServeError as error:
                fail(str(error))

    guarded(body)


@app.command()
def report(
    lot: Annotated[str, typer.Option(help="The IMU lot.")],
    report_format: Annotated[
        ReportFormat, typer.Option("--format", help="html, pdf or csv.")
    ] = "html",
    out: Annotated[
        Path | None, typer.Option(help="Output file (default report-LOT.FORMAT; - for stdout).")
    ] = None,
    include_superseded: Annotated[
        bool, typer.Option(help="Also count superseded calibration versions.")
    ] = False,
    db: DbOption = None,
) -> None:
    """Write the batch report of an IMU lot: yield, failure reasons, distributions, outliers."""
    # Imported here: the plotting and PDF stack stays out of the other commands.
    from turncal.service.reports.lot import LotReportError
    from turncal.service.reports.render import lot_report

    def body() -> None:
        with opened_store(db, existing=True) as (store, _):
            try:
                document = lot_report(store, lot, report_format, include_superseded)
            except LotReportError as error:
                fail(str(error))
        if out == Path("-"):
            sys.stdout.buffer.write(document)
            return
        target = out or Path(report_filename(lot, report_format))
        try:
            target.write_bytes(document)
        except OSError as error:
            fail(f"cannot write the report to {target}: {error.strerror or error}")
        errors.print(f"lot {lot}: {report_format} report written to {target}", highlight=False)

    guarded(body)


@keys_app.command("create")
def keys_create(
    role: Annotated[Role, typer.Option(help="station, technician or admin.")],
    name: Annotated[str | None, typer.Option(help="Who holds the key (default: the role).")] = None,
    db: DbOption = None,
) -> None:
    """Create an API key and print it, once: it is stored only as a hash."""

    def body() -> None:
        with opened_store(db) as (store, _):
            key_id, full_key = issue_key(store, role, name or role)
        print(full_key, flush=True)
        errors.print(f"key {key_id} ({role}): keep it now, it cannot be shown again")

    guarded(body)


@keys_app.command("list")
def keys_list(db: DbOption = None) -> None:
    """List the API keys (never the keys themselves)."""

    def body() -> None:
        with opened_store(db, existing=True) as (store, _):
            table = Table("id", "name", "role", "prefix", "created", "revoked")
            for key in store.api_keys():
                cells = (key["id"], key["name"], key["role"], key["prefix"], key["created_at"])
                table.add_row(*(str(cell) for cell in cells), key["revoked_at"] or "")
            console.print(table)

    guarded(body)


@keys_app.command("revoke")
def keys_revoke(key_id: int, db: DbOption = None) -> None:
    """Revoke an API key: the service refuses it from the next request on."""

    def body() -> None:
        with opened_store(db, existing=True) as (store, _):
            store.revoke_api_key(key_id)
        console.print(f"key {key_id} revoked")

    guarded(body)


if __name__ == "__main__":
    app()
