"""``turncal write``: an approved calibration into the unit, saved, read back, verified."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Annotated, Any

import typer

from turncal.service.cli.calibrate import chosen_station
from turncal.service.cli.common import (
    FAILED,
    PASSED,
    ConfigOption,
    DbOption,
    JsonOption,
    exit_codes,
    opened_store,
    results_console,
    station_file,
)
from turncal.service.cli.output import check_json_target, progress_bar, progress_printer, write_json
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import SearchPath, load_profile
from turncal.service.station.connections import build_drivers
from turncal.service.station.run_control import RunHooks
from turncal.service.station.runner import RunContext, RunResult, execute_run
from turncal.service.station.unit_compensation import WriteReport
from turncal.service.station.write_unit import VERIFY_PROFILE, write_approved
from turncal.service.store.runs import RunRequest, SlotRequest


def write(
    serial: Annotated[str, typer.Argument(help="Serial of the unit in the slot.")],
    slot: Annotated[int, typer.Option(help="Slot the unit is in.")],
    version: Annotated[
        int | None, typer.Option(help="Approved version to write (default: the active one).")
    ] = None,
    verify: Annotated[
        bool,
        typer.Option(help="Then run the verification plan and check K = I, b = 0."),
    ] = True,
    profile: Annotated[
        list[str] | None,
        typer.Option("--profile", help=f"Verification profile (default {VERIFY_PROFILE!r})."),
    ] = None,
    config: ConfigOption = None,
    turntable: Annotated[str | None, typer.Option(help="DRIVER+URL override.")] = None,
    imu: Annotated[list[str] | None, typer.Option(help="SLOT=FORMAT+URL override.")] = None,
    actor: Annotated[str, typer.Option(help="Who writes, for the audit log.")] = "cli",
    json_out: JsonOption = None,
    db: DbOption = None,
) -> None:
    """Write an approved calibration into the unit (K^-1 and b into its compensation
    registers), save it, read it back, and verify it on the table."""
    out = results_console(json_out)
    with exit_codes():
        check_json_target(json_out)
        chosen = station_file(config, False, None, bool(turntable or imu))
        assert chosen is not None  # not the in-process bench: its units take no calibration
        station = chosen_station(chosen, slot, None, turntable, imu)
        drivers = build_drivers(station, {slot: serial})
        with opened_store(db, existing=True) as (store, raw_dir), progress_bar() as progress:
            context = RunContext(station, drivers, store, raw_dir)
            hooks = RunHooks(progress=progress_printer(progress))
            report, result = asyncio.run(
                _write_then_verify(context, slot, serial, version, actor, verify, profile, hooks)
            )
        out.print(
            f"unit {serial} v{report.version} written into slot {slot}, saved; read back "
            f"within {report.readback_difference:.2g}"
        )
        payload: dict[str, Any] = {"write": report.as_json()}
        code = PASSED
        if result is not None:
            for check in result.verifications.values():
                out.print(check.summary())
            for failed_slot, reason in result.failed_slots.items():
                out.print(f"slot {failed_slot}: {reason}")
            checks = [check.as_json() for check in result.verifications.values()]
            payload["verification"] = {"run_id": result.run_id, "units": checks}
            passed = all(check.passed for check in result.verifications.values())
            code = PASSED if passed and not result.failed_slots else FAILED
        write_json(json_out, payload)
        raise typer.Exit(code)


async def _write_then_verify(
    context: RunContext,
    slot: int,
    serial: str,
    version: int | None,
    actor: str,
    verify: bool,
    profiles: list[str] | None,
    hooks: RunHooks,
) -> tuple[WriteReport, RunResult | None]:
    """The write on the unit's own link, then (``verify``) the verification run, on one
    event loop (the drivers' links belong to it)."""
    imu = context.drivers.imus[slot]
    station = context.station
    timeout_s = station.turntable.timeout_s
    try:
        async with asyncio.timeout(timeout_s * 5):
            await imu.connect()
        report = await write_approved(
            imu,
            station.slot_by_id(slot).format,
            context.store,
            slot,
            serial,
            version,
            actor,
            timeout_s,
        )
    finally:
        with contextlib.suppress(Exception):
            await imu.close()
    if not verify:
        return report, None
    return report, await _verify(context, slot, report, profiles, hooks)


async def _verify(
    context: RunContext,
    slot: int,
    report: WriteReport,
    profiles: list[str] | None,
    hooks: RunHooks,
) -> RunResult:
    """The verification run of the written unit, in the lot and part of its version."""
    store = context.store
    record = store.calibration(report.serial, report.version)
    calibrated = store.run(record.run_id).slot_of(report.serial)
    search = SearchPath.of(context.station)
    names = tuple(profiles or [VERIFY_PROFILE])
    plan = accept_plan([load_profile(name, search) for name in names], context.station)
    requests = [SlotRequest(slot, report.serial, calibrated.lot, calibrated.part)]
    request = RunRequest(tuple(requests), names, calibrated.lot, calibrated.part, verify=True)
    return await execute_run(context, requests, plan, hooks, request=request)
