"""API keys and roles: who may do what on the station service.

A key is ``tc_<prefix>_<secret>``: the prefix (8 lower-case hex digits) finds
the stored key, the secret (``secrets.token_urlsafe(32)``, 256 bits) proves it.
Only the SHA-256 of the whole key is stored.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass
from typing import Literal

from turncal.service.store import Store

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


def issue_key(store: Store, role: Role, name: str) -> tuple[int, str]:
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


def authenticate(store: Store, presented: str) -> Principal | None:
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
