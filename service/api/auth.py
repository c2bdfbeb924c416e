"""Who is calling: role checks of bearer API keys, and the audit of every mutating request."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from turncal.service.api.limits import PRINCIPAL, unauthenticated
from turncal.service.api.problems import ApiProblem
from turncal.service.store import Store, StoreError
from turncal.service.store.keys import Principal, Role

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
AUDIT_DETAIL = "audit_detail"  # the request-state entry of facts for the audit

bearer = HTTPBearer(auto_error=False, description="An API key from `turncal keys create`.")
log = logging.getLogger(__name__)


def requires(role: Role) -> Callable[..., Principal]:
    """A dependency admitting keys of ``role`` or above: 401 without a valid key, 403 below it.

    ``RequestLimits`` (``limits.py``) has authenticated the key before the body was
    read; ``credentials`` is declared so that the OpenAPI document names the scheme.
    """

    def check(
        request: Request,
        credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
    ) -> Principal:
        principal: Principal | None = getattr(request.state, PRINCIPAL, None)
        if principal is None:
            raise unauthenticated(credentials is not None)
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
