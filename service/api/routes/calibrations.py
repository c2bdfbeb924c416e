"""Calibration versions of a unit: history, the active one, review, exports."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Path, Query, Request
from fastapi.responses import Response

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import StationKey, TechnicianKey, note_audit
from turncal.service.api.caching import IMMUTABLE, immutable, revalidate
from turncal.service.api.models import (
    ROW_ID_MAX,
    Approval,
    CalibrationResiduals,
    CalibrationView,
    CompensationWrite,
    Revocation,
)
from turncal.service.api.problems import problem_responses
from turncal.service.api.routes.units import Serial, known_unit
from turncal.service.calibration import exports
from turncal.service.calibration.export_formats import (
    EXPORT_FORMATS,
    WRITERS,
    ExportFormat,
    export_document,
)
from turncal.service.calibration.records import CalibrationRecord, ParameterEstimate
from turncal.service.calibration.residuals import calibration_residuals
from turncal.service.calibration.units import report_scale, report_value
from turncal.service.store import Store
from turncal.service.store.reviews import approval

router = APIRouter(prefix=API_PREFIX, tags=["calibrations"])

Version = Annotated[int, Path(ge=1, le=ROW_ID_MAX, description="Calibration version (1, 2, ...).")]
READ_RESPONSES = problem_responses(401, 403, 404, 422)
REVIEW_RESPONSES = problem_responses(401, 403, 404, 409, 422)


def parameter_view(name: str, value: ParameterEstimate) -> dict[str, Any]:
    """A parameter in SI and in report units (K diagonal relative to 1)."""
    factor, report_unit = report_scale(name)
    return {
        "estimate": value.estimate,
        "sigma": value.sigma,
        "unit": exports.UNITS.get(name.rsplit(".", 1)[0], exports.UNITS["K"]),
        "report_estimate": report_value(name, value.estimate),
        "report_sigma": value.sigma * factor,
        "report_unit": report_unit,
    }


def calibration_view(store: Store, record: CalibrationRecord) -> dict[str, Any]:
    """A calibration version with its approval state, reviews and verdict."""
    reviews = store.reviews(record.serial)
    return {
        "serial": record.serial,
        "version": record.version,
        "run_id": record.run_id,
        "created_at": record.created_at,
        "solver_version": record.solver_version,
        "solver_mode": record.solver_mode,
        "profile_hash": record.profile_hash,
        "active": store.active_version(record.serial) == record.version,
        "approval": approval(reviews, record.version),
        "reviews": [review for review in reviews if review["version"] == record.version],
        "part": record.part,
        "limits_version": record.limits_version,
        "passed": record.passed,
        "failures": record.failures,
        "params": {name: parameter_view(name, value) for name, value in record.params.items()},
        "bias_drift": record.bias_drift,
        "lever_arm_error": record.lever_arm_error,
        "residual_rms": record.residual_rms,
        "condition": record.condition,
        "window_ids": record.window_ids,
    }


@router.get(
    "/units/{serial}/calibrations",
    response_model=list[CalibrationView],
    responses=READ_RESPONSES,
    dependencies=[Depends(revalidate)],
)
def list_calibrations(serial: Serial, engine: EngineDep, _: StationKey) -> list[dict[str, Any]]:
    """Every calibration version of the unit, oldest first."""
    known_unit(engine.store, serial)
    return [calibration_view(engine.store, record) for record in engine.store.history(serial)]


@router.get(
    "/units/{serial}/calibration",
    response_model=CalibrationView,
    responses=READ_RESPONSES,
    dependencies=[Depends(revalidate)],
)
def active_calibration(serial: Serial, engine: EngineDep, _: StationKey) -> dict[str, Any]:
    """The unit's active calibration (404 when none is active)."""
    return calibration_view(engine.store, engine.store.calibration(serial))


@router.get(
    "/units/{serial}/calibrations/{version}",
    response_model=CalibrationView,
    responses=READ_RESPONSES,
    dependencies=[Depends(revalidate)],
)
def get_calibration(
    serial: Serial, version: Version, engine: EngineDep, _: StationKey
) -> dict[str, Any]:
    """One calibration version."""
    return calibration_view(engine.store, engine.store.calibration(serial, version))


@router.get(
    "/units/{serial}/calibrations/{version}/residuals",
    response_model=CalibrationResiduals,
    responses=READ_RESPONSES,
    dependencies=[Depends(immutable)],
)
def get_residuals(
    serial: Serial, version: Version, engine: EngineDep, _: StationKey
) -> dict[str, Any]:
    """Each window's error before and after this version (accel mg, gyro deg/h)."""
    record = engine.store.calibration(serial, version)
    used = set(record.window_ids)
    windows = [window for window in engine.store.windows(record.run_id) if window.id in used]
    return calibration_residuals(record, windows)


@router.post(
    "/units/{serial}/calibrations/{version}/approve",
    response_model=CalibrationView,
    responses=REVIEW_RESPONSES,
)
def approve_calibration(
    serial: Serial,
    version: Version,
    engine: EngineDep,
    principal: TechnicianKey,
    body: Annotated[Approval | None, Body()] = None,
) -> dict[str, Any]:
    """Approve a version for flashing (409 when it is revoked or failed its limits)."""
    reason = None if body is None else body.reason
    record = engine.store.review_calibration(serial, version, "approve", principal.name, reason)
    return calibration_view(engine.store, record)


@router.post(
    "/units/{serial}/calibrations/{version}/revoke",
    response_model=CalibrationView,
    responses=REVIEW_RESPONSES,
)
def revoke_calibration(
    serial: Serial, version: Version, body: Revocation, engine: EngineDep, principal: TechnicianKey
) -> dict[str, Any]:
    """Revoke a version; the unit's active pointer moves off it."""
    record = engine.store.review_calibration(serial, version, "revoke", principal.name, body.reason)
    return calibration_view(engine.store, record)


@router.post(
    "/units/{serial}/compensation",
    responses=problem_responses(401, 403, 404, 409, 422, 503),
)
async def write_compensation(
    serial: Serial,
    body: CompensationWrite,
    request: Request,
    engine: EngineDep,
    principal: StationKey,
) -> dict[str, Any]:
    """Write an approved version into the unit (K^-1 and b into its compensation registers),
    save it and read it back; 409 when the version is not approved, another unit is in the
    slot, or the unit takes no user calibration. Verify it with a run with ``verify``."""
    report = await engine.write_unit(serial, body.slot, body.version, principal.name)
    note_audit(request, version=report["version"], slot=body.slot)
    return report


EXPORT_CONTENT = {
    media_type: {"schema": {"type": "object" if media_type.endswith("json") else "string"}}
    for _, media_type, _ in WRITERS.values()
}
NOTES_HEADER = "Turncal-Export-Notes"


@router.get(
    "/units/{serial}/calibrations/{version}/export",
    response_class=Response,
    responses={
        200: {
            "description": "The calibration in turncal's formats or a consuming tool's.",
            "content": EXPORT_CONTENT,
            "headers": {
                NOTES_HEADER: {
                    "description": "What the format cannot express, '; '-separated (if any).",
                    "schema": {"type": "string"},
                }
            },
        },
        **READ_RESPONSES,
    },
)
def export_calibration(
    serial: Serial,
    version: Version,
    engine: EngineDep,
    _: StationKey,
    export_format: Annotated[
        ExportFormat, Query(alias="format", description=", ".join(EXPORT_FORMATS) + ".")
    ] = "json",
) -> Response:
    """Export a version: turncal's JSON (with units and format version), CSV or C header,
    or the file of imucal, imu_tk (a triad each), ArduPilot or PX4.

    Immutable, as the version is: the lot is the one the version was calibrated in.
    """
    record = engine.store.calibration(serial, version)
    document = export_document(record, engine.store.unit_of_version(record), export_format)
    headers = {"Cache-Control": IMMUTABLE}
    if export_format != "json":
        headers["Content-Disposition"] = f'attachment; filename="{document.filename}"'
    if document.notes:
        headers[NOTES_HEADER] = "; ".join(document.notes)
    return Response(document.text, media_type=document.media_type, headers=headers)
