"""API keys: list, create (the key is shown once), revoke. Admin only."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path

from turncal.service.api import API_PREFIX, EngineDep
from turncal.service.api.auth import AdminKey
from turncal.service.api.models import ROW_ID_MAX, IssuedKey, KeyView, NewKey
from turncal.service.api.problems import ApiProblem, problem_responses
from turncal.service.store import Store
from turncal.service.store.keys import issue_key

router = APIRouter(prefix=API_PREFIX, tags=["keys"])

KeyId = Annotated[int, Path(ge=1, le=ROW_ID_MAX, description="Key id.")]


def key_view(store: Store, key_id: int) -> dict[str, Any]:
    for key in store.api_keys():
        if key["id"] == key_id:
            return key
    raise ApiProblem(404, "not-found", f"unknown key {key_id}", key_id=key_id)


@router.get("/keys", response_model=list[KeyView], responses=problem_responses(401, 403))
def list_keys(engine: EngineDep, _: AdminKey) -> list[dict[str, Any]]:
    """Every key, revoked ones included; never the key or its hash."""
    return engine.store.api_keys()


@router.post(
    "/keys", status_code=201, response_model=IssuedKey, responses=problem_responses(401, 403, 422)
)
def create_key(body: NewKey, engine: EngineDep, _: AdminKey) -> dict[str, Any]:
    """Create a key; the answer holds the whole key, which is not stored and not shown again."""
    key_id, full_key = issue_key(engine.store, body.role, body.name)
    return key_view(engine.store, key_id) | {"key": full_key}


@router.post(
    "/keys/{key_id}/revoke",
    response_model=KeyView,
    responses=problem_responses(401, 403, 404, 409, 422),
)
def revoke_key(key_id: KeyId, engine: EngineDep, _: AdminKey) -> dict[str, Any]:
    """Revoke a key: it is refused from the next request on."""
    engine.store.revoke_api_key(key_id)
    return key_view(engine.store, key_id)
