"""Who is calling: bearer API keys, role checks, and the audit of every mutating request."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from turncal.service.api import EngineDep
from turncal.service.api.problems import ApiProblem
from turncal.service.store import Store, StoreError
from turncal.service.store.keys import Principal, Role, authenticate

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
PRINCIPAL = "principal"  # request-state entries the audit reads
AUDIT_DETAIL = "audit_detail"

bearer = HTTPBearer(auto_error=False, description="An API key from `turncal keys create`.")
log = logging.getLogger(__name__)


def requires(role: Role) -> Callable[..., Principal]:
    """A dependency admitting keys of ``role`` or above: 401 without a valid key, 403 below it.

    It reads the store, so it is a plain function: FastAPI runs it off the event loop.
    """

    def check(
        request: Request,
        engine: EngineDep,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
    ) -> Principal:
        if credentials is None:
            raise ApiProblem(
                401,
                "unauthenticated",
                "an API key is required: Authorization: Bearer <key>",
                {"WWW-Authenticate": "Bearer"},
            )
        principal = authenticate(engine.store, credentials.credentials)
        if principal is None:
            raise ApiProblem(
                401,
                "unauthenticated",
                "the API key is not valid: malformed, unknown or revoked",
                {"WWW-Authenticate": 'Bearer error="invalid_token"'},
            )
        setattr(request.state, PRINCIPAL, principal)
        if not principal.allows(role):
            raise ApiProblem(
                403,
                "forbidden",
                f"this needs the {role} role; key {principal.name!r} has the {principal.role} role",
                required_role=role,
            )
        return principal

    return check


StationKey = Annotated[Principal, Depends(requires("station"))]
TechnicianKey = Annotated[Principal, Depends(requires("technician"))]
AdminKey = Annotated[Principal, Depends(requires("admin"))]


def note_audit(request: Request, **detail: Any) -> None:
    """Add facts (e.g. the id of a started run) to this request's audit entry."""
    setattr(request.state, AUDIT_DETAIL, getattr(request.state, AUDIT_DETAIL, {}) | detail)


class AuditMiddleware:
    """Records every mutating request, refused ones included, before its answer leaves."""

    def __init__(self, app: ASGIApp, store: Store) -> None:
        self.app = app
        self.store = store

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in SAFE_METHODS:
            await self.app(scope, receive, send)
            return
        state: dict[str, Any] = scope.setdefault("state", {})
        recorded = False

        async def send_after_record(message: Message) -> None:
            nonlocal recorded
            if message["type"] == "http.response.start" and not recorded:
                recorded = True
                self.record(scope, state, message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_after_record)
        except Exception:
            if not recorded:
                self.record(scope, state, 500)
            raise

    def record(self, scope: Scope, state: dict[str, Any], status: int) -> None:
        principal: Principal | None = state.get(PRINCIPAL)
        try:
            self.store.add_audit(
                principal.name if principal else "anonymous",
                principal.key_id if principal else None,
                principal.role if principal else None,
                scope["method"],
                scope["path"],
                status,
                state.get(AUDIT_DETAIL),
            )
        except StoreError:
            log.exception(
                "audit of %s %s (status %d) not recorded", scope["method"], scope["path"], status
            )
