"""API keys and roles: who may do what on the station service, and the keys' table.

A key is ``tc_<prefix>_<secret>``: the prefix (8 lower-case hex digits) finds
the stored key, the secret (``secrets.token_urlsafe(32)``, 256 bits) proves it.
Only the SHA-256 of the whole key is stored, never the secret.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass
from typing import Any, Literal

from sqlalchemy import insert, select, update

from turncal.service.store.base import StoreBase, StoreError
from turncal.service.store.schema import api_keys, utc_now

Role = Literal["station", "technician", "admin"]
ROLES: tuple[Role, ...] = ("station", "technician", "admin")  # each includes the ones before it

KEY_PATTERN = re.compile(r"^tc_(?P<prefix>[0-9a-f]{8})_(?P<secret>[A-Za-z0-9_-]{43})$")


def key_hash(key: str) -> str:
    """SHA-256 hex of a whole key.

    A fast hash is enough here: the secret is 256 random bits, so there is no
    dictionary to guess from; slow password hashes protect low-entropy secrets.
    """
    return hashlib.sha256(key.encode()).hexdigest()


def new_key(role: Role, name: str) -> tuple[str, str, str]:
    """A fresh key for ``role``: (full key, prefix, key hash). ``name`` is not part of it."""
    if role not in ROLES:
        raise ValueError(f"role {role!r} for key {name!r}: expected one of {', '.join(ROLES)}")
    prefix = secrets.token_hex(4)
    full_key = f"tc_{prefix}_{secrets.token_urlsafe(32)}"
    return full_key, prefix, key_hash(full_key)


class KeyTables(StoreBase):
    """The keys' table: public prefix, hash, role, holder's name, revocation."""

    def add_api_key(self, name: str, role: str, prefix: str, key_hash: str) -> int:
        """Store a new key by its public prefix and hash; its id."""
        with self._write(f"add API key {name!r}") as conn:
            taken = conn.execute(select(api_keys.c.id).where(api_keys.c.prefix == prefix)).first()
            if taken is not None:
                raise StoreError(f"an API key with prefix {prefix} exists already")
            new = insert(api_keys).values(
                name=name, role=role, prefix=prefix, key_hash=key_hash, created_at=utc_now()
            )
            key_id: int = conn.execute(new.returning(api_keys.c.id)).scalar_one()
        return key_id

    def api_key(self, prefix: str) -> dict[str, Any] | None:
        """The key with this prefix (revoked or not, with its hash), or None."""
        with self._read("read API key") as conn:
            row = conn.execute(select(api_keys).where(api_keys.c.prefix == prefix)).mappings()
            found = row.first()
        return None if found is None else dict(found)

    def api_keys(self) -> list[dict[str, Any]]:
        """Every key, oldest first, without the hashes."""
        columns = [c for c in api_keys.columns if c.name != "key_hash"]
        with self._read("list API keys") as conn:
            rows = conn.execute(select(*columns).order_by(api_keys.c.id)).mappings()
            return [dict(row) for row in rows]

    def revoke_api_key(self, key_id: int) -> None:
        """Revoke a key for good; revoking it again changes nothing."""
        with self._write(f"revoke API key {key_id}") as conn:
            found = conn.execute(select(api_keys.c.revoked_at).where(api_keys.c.id == key_id))
            row = found.first()
            if row is None:
                raise StoreError(f"unknown key {key_id}")
            if row.revoked_at is None:
                conn.execute(
                    update(api_keys).where(api_keys.c.id == key_id).values(revoked_at=utc_now())
                )


def issue_key(store: KeyTables, role: Role, name: str) -> tuple[int, str]:
    """Create and store a key; returns (key id, full key). The full key is not kept."""
    while True:
        full_key, prefix, hashed = new_key(role, name)
        if store.api_key(prefix) is None:  # a prefix must find one key only
            return store.add_api_key(name, role, prefix, hashed), full_key


@dataclass(frozen=True)
class Principal:
    """The holder of a valid key."""

    key_id: int
    name: str
    role: Role

    def allows(self, role: Role) -> bool:
        """True when this principal's role is ``role`` or above it."""
        return ROLES.index(self.role) >= ROLES.index(role)


def authenticate(store: KeyTables, presented: str) -> Principal | None:
    """The principal of a presented key, or None when it is malformed, unknown or revoked."""
    match = KEY_PATTERN.match(presented)
    if match is None:
        return None
    stored = store.api_key(match["prefix"])
    if stored is None or stored["revoked_at"] is not None:
        return None
    if not hmac.compare_digest(key_hash(presented), stored["key_hash"]):
        return None
    role = stored["role"]
    if role not in ROLES:
        return None
    return Principal(int(stored["id"]), str(stored["name"]), role)
