"""Every error as an RFC 9457 problem: ``application/problem+json``.

Members: ``type`` (a URI reference naming the kind of problem; ``about:blank``
for plain HTTP errors), ``title``, ``status``, ``detail``, ``instance`` (the
request path), plus extension members such as ``run_id`` or ``errors``.
"""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from turncal.service.station.engine import (
    EngineError,
    IdempotencyConflict,
    InvalidState,
    StartRefused,
    TableBusy,
    UnknownRun,
    WriteRefused,
)
from turncal.service.store import StoreError
from turncal.service.store.lifecycle import TransitionRefused

PROBLEM_MEDIA_TYPE = "application/problem+json"
PROBLEM_TYPE_ROOT = "/problems/"  # relative URI references, resolved against the service


class ApiProblem(Exception):
    """Raised anywhere in a request to answer with a problem."""

    def __init__(
        self,
        status: int,
        kind: str,
        detail: str,
        headers: dict[str, str] | None = None,
        **extensions: Any,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.kind = kind
        self.detail = detail
        self.headers = headers
        self.extensions = extensions


def problem_response(
    request: Request,
    status: int,
    kind: str | None,
    detail: str,
    headers: dict[str, str] | None = None,
    **extensions: Any,
) -> JSONResponse:
    """The response for a problem; ``kind`` None means a plain HTTP error (``about:blank``)."""
    body = problem_body(status, kind, detail, request.url.path, extensions)
    return JSONResponse(body, status, headers=headers, media_type=PROBLEM_MEDIA_TYPE)


def problem_body(
    status: int, kind: str | None, detail: str, instance: str, extensions: dict[str, Any]
) -> dict[str, Any]:
    """An RFC 9457 problem document for a request to the path ``instance``."""
    return {
        "type": "about:blank" if kind is None else PROBLEM_TYPE_ROOT + kind,
        "title": HTTPStatus(status).phrase,
        "status": status,
        "detail": detail,
        "instance": instance,
        **jsonable_encoder(extensions),
    }


def _field(location: tuple[int | str, ...]) -> str:
    return ".".join(str(part) for part in location)


def _shown(value: Any) -> Any:
    """A rejected input as JSON can carry it (bodies may hold any bytes)."""
    return jsonable_encoder(value, custom_encoder={bytes: _text})


def _text(raw: bytes) -> str:
    return raw.decode("utf-8", "replace")


def validation_errors(error: RequestValidationError) -> list[dict[str, Any]]:
    """Each rejected field: dotted location, message and the value it had."""
    return [
        {
            "field": _field(tuple(item["loc"])),
            "message": item["msg"],
            "value": _shown(item.get("input")),
        }
        for item in error.errors()
    ]


def validation_detail(errors: list[dict[str, Any]]) -> str:
    first = errors[0]
    shown = "" if isinstance(first["value"], dict) else f" (got {first['value']!r})"
    more = f"; and {len(errors) - 1} more" if len(errors) > 1 else ""
    return f"{first['field']}: {first['message']}{shown}{more}"


def engine_problem(error: EngineError) -> ApiProblem:
    """The problem for an engine refusal: which status, which members."""
    detail = str(error)
    if isinstance(error, UnknownRun):
        return ApiProblem(404, "unknown-run", detail, run_id=error.run_id)
    if isinstance(error, TableBusy):
        return ApiProblem(409, "table-busy", detail, run_id=error.run_id)
    if isinstance(error, InvalidState):
        return ApiProblem(
            409, "invalid-state", detail, run_id=error.run_id, run_status=error.status
        )
    if isinstance(error, StartRefused):
        return ApiProblem(422, "start-refused", detail, field=error.field, value=error.value)
    if isinstance(error, WriteRefused):
        return ApiProblem(409, "write-refused", detail)
    if isinstance(error, IdempotencyConflict):
        return ApiProblem(
            422,
            "idempotency-conflict",
            detail,
            field="Idempotency-Key",
            value=error.key,
            run_id=error.run_id,
        )
    return ApiProblem(503, "unavailable", detail)  # the table did not answer


def store_problem(error: StoreError) -> ApiProblem:
    """Unknown units, versions and keys are 404; refused transitions are 409."""
    detail = str(error)
    if detail.startswith("unknown ") or " has no " in detail:
        return ApiProblem(404, "not-found", detail)
    return ApiProblem(409, "refused", detail)


def install_problem_handlers(app: FastAPI) -> None:
    """Answer every error, FastAPI's own included, with a problem."""

    async def on_problem(request: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, ApiProblem)
        return problem_response(
            request, error.status, error.kind, error.detail, error.headers, **error.extensions
        )

    async def on_engine(request: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, EngineError)
        return await on_problem(request, engine_problem(error))

    async def on_store(request: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, StoreError)
        return await on_problem(request, store_problem(error))

    async def on_transition(request: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, TransitionRefused)
        problem = ApiProblem(
            409, "invalid-state", str(error), run_id=error.run_id, run_status=error.current
        )
        return await on_problem(request, problem)

    async def on_http(request: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, HTTPException)
        headers = dict(error.headers) if error.headers else None
        return problem_response(request, error.status_code, None, str(error.detail), headers)

    async def on_validation(request: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, RequestValidationError)
        errors = validation_errors(error)
        detail = validation_detail(errors) if errors else "the request is not valid"
        return problem_response(request, 422, "validation", detail, errors=errors)

    async def on_failure(request: Request, error: Exception) -> JSONResponse:
        # Starlette re-raises the error after this answer, so the server logs it.
        return problem_response(request, 500, None, f"the service failed: {type(error).__name__}")

    app.add_exception_handler(ApiProblem, on_problem)
    app.add_exception_handler(EngineError, on_engine)
    app.add_exception_handler(StoreError, on_store)
    app.add_exception_handler(TransitionRefused, on_transition)
    app.add_exception_handler(HTTPException, on_http)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(Exception, on_failure)


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries: these statuses answer with a problem.

    The app's OpenAPI document gives every error response the problem schema.
    """
    return {status: {"description": HTTPStatus(status).phrase} for status in statuses}
