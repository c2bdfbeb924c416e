"""Commands that read or amend the store: units, show, thermal, export, report, keys."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from turncal.service.calibration.export_formats import ExportFormat, export_document
from turncal.service.calibration.units import report_scale, report_value
from turncal.service.cli.common import (
    DbOption,
    JsonOption,
    UsageError,
    console,
    err_console,
    exit_codes,
    opened_store,
    results_console,
)
from turncal.service.cli.output import check_json_target, verdict, write_json
from turncal.service.reports import ReportFormat, report_filename
from turncal.service.reports.unit_thermal import (
    thermal_model_c_header,
    thermal_model_json,
    unit_thermal_model,
)
from turncal.service.store.keys import Role, issue_key

keys_app = typer.Typer(help="API keys of the station service.", no_args_is_help=True)


def units(
    lot: Annotated[str | None, typer.Option(help="Only this lot.")] = None, db: DbOption = None
) -> None:
    """List units with their active and newest calibration version and its verdict."""
    with exit_codes(), opened_store(db, existing=True) as (store, _):
        table = Table("serial", "part", "lot", "active", "newest", "verdict")
        for unit in store.unit_summaries(lot):
            active, newest = unit["active_version"], unit["latest_version"]
            table.add_row(
                unit["serial"],
                unit["part"],
                unit["lot"],
                "-" if active is None else f"v{active}",
                "-" if newest is None else f"v{newest}",
                "-" if newest is None else verdict(unit["passed"]),
            )
        console.print(table)


def show(serial: str, db: DbOption = None) -> None:
    """A unit's calibration history: versions, runs, verdicts, and the active one (*)."""
    with exit_codes(), opened_store(db, existing=True) as (store, _):
        history = store.history(serial)
        if not history:
            raise UsageError(f"unit {serial} has no calibration")
        active = store.active_version(serial)  # None when every version failed or was revoked
        table = Table("version", "run", "created", "solver", "profile hash", "verdict", "active")
        table.title = f"unit {serial}" + ("" if active else " (no active version)")
        for record in history:
            table.add_row(
                str(record.version),
                str(record.run_id),
                record.created_at,
                f"{record.solver_version} {record.solver_mode}",
                record.profile_hash[:12],
                verdict(record.passed),
                "*" if record.version == active else "",
            )
        console.print(table)


def thermal(
    serial: str,
    c_header: Annotated[
        Path | None, typer.Option("--c-header", help="Also write the model as a C header here.")
    ] = None,
    json_out: JsonOption = None,
    db: DbOption = None,
) -> None:
    """A unit's thermal model: each parameter over the temperatures of its calibrations
    (one per run), polynomials of orders 0 to 3 averaged by their Akaike weights."""
    out = results_console(json_out)
    with exit_codes(), opened_store(db, existing=True) as (store, _):
        check_json_target(json_out)
        if c_header is not None and not c_header.parent.is_dir():
            raise UsageError(f"--c-header {c_header}: no folder {c_header.parent}")
        model = unit_thermal_model(store, serial)
        table = Table("parameter", "order", "at reference", "sigma", "unit", "valid degC")
        points = ", ".join(f"v{p.record.version} {p.temperature_c:.1f}" for p in model.points)
        table.title = f"unit {serial}: calibrations at {points} degC"
        for name, fit in model.parameters.items():
            factor, unit = report_scale(name)
            value, sigma = fit.value(fit.reference_c)
            table.add_row(
                name,
                str(fit.order),
                f"{report_value(name, float(value[0])):.4g}",
                f"{float(sigma[0]) * factor:.3g}",
                unit,
                f"{fit.valid_c[0]:.1f}..{fit.valid_c[1]:.1f}",
            )
        out.print(table)
        write_json(json_out, thermal_model_json(model))
        if c_header is not None:
            try:
                c_header.write_text(thermal_model_c_header(store, model), encoding="utf-8")
            except OSError as error:
                raise UsageError(f"cannot write {c_header}: {error.strerror or error}") from None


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

    with exit_codes():
        with opened_store(db, existing=True) as (store, _):
            try:
                document = lot_report(store, lot, report_format, include_superseded)
            except LotReportError as error:
                raise UsageError(str(error)) from None
        if out == Path("-"):
            sys.stdout.buffer.write(document)
            return
        target = out or Path(report_filename(lot, report_format))
        try:
            target.write_bytes(document)
        except OSError as error:
            raise UsageError(
                f"cannot write the report to {target}: {error.strerror or error}"
            ) from None
        err_console.print(f"lot {lot}: {report_format} report written to {target}", highlight=False)


def export(
    serial: str,
    export_format: Annotated[
        ExportFormat, typer.Option("--format", help="turncal's json, csv, c, or a tool's file.")
    ],
    version: Annotated[
        int | None, typer.Option(min=1, help="The version (default: the active one).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Output file (default SERIAL-vVERSION.EXT; - for stdout)."),
    ] = None,
    db: DbOption = None,
) -> None:
    """Export a calibration version: the bytes of the API's ``.../export?format=F``.

    Formats: json, csv, c (turncal's); imucal, imutk-accel, imutk-gyro, ardupilot, px4.
    """
    with exit_codes():
        with opened_store(db, existing=True) as (store, _):
            if version is None and store.unit(serial) and store.active_version(serial) is None:
                raise UsageError(
                    f"unit {serial} has no active calibration version; name one with --version"
                )
            record = store.calibration(serial, version)
            document = export_document(record, store.unit_of_version(record), export_format)
        for note in document.notes:  # what the format cannot express (in the file too)
            err_console.print(f"note: {note}", highlight=False, soft_wrap=True)
        if out == Path("-"):
            sys.stdout.buffer.write(document.text.encode())  # byte for byte: CSV ends lines CRLF
            return
        target = out or Path(document.filename)
        try:
            target.write_text(document.text, encoding="utf-8")
        except OSError as error:
            raise UsageError(
                f"cannot write the export to {target}: {error.strerror or error}"
            ) from None
        err_console.print(
            f"unit {serial} v{record.version}: {export_format} export written to {target}",
            highlight=False,
        )


@keys_app.command("create")
def keys_create(
    role: Annotated[Role, typer.Option(help="station, technician or admin.")],
    name: Annotated[str | None, typer.Option(help="Who holds the key (default: the role).")] = None,
    db: DbOption = None,
) -> None:
    """Create an API key and print it, once: it is stored only as a hash."""
    with exit_codes(), opened_store(db) as (store, _):
        key_id, full_key = issue_key(store, role, name or role)
    print(full_key, flush=True)
    err_console.print(f"key {key_id} ({role}): keep it now, it cannot be shown again")


@keys_app.command("list")
def keys_list(db: DbOption = None) -> None:
    """List the API keys (never the keys themselves)."""
    with exit_codes(), opened_store(db, existing=True) as (store, _):
        table = Table("id", "name", "role", "prefix", "created", "revoked")
        for key in store.api_keys():
            cells = (key["id"], key["name"], key["role"], key["prefix"], key["created_at"])
            table.add_row(*(str(cell) for cell in cells), key["revoked_at"] or "")
        console.print(table)


@keys_app.command("revoke")
def keys_revoke(key_id: int, db: DbOption = None) -> None:
    """Revoke an API key: the service refuses it from the next request on."""
    with exit_codes(), opened_store(db, existing=True) as (store, _):
        store.revoke_api_key(key_id)
    console.print(f"key {key_id} revoked")
