"""What the station service is asked to do, and the ways the engine refuses.

Each refusal names what was wrong; the API maps them to HTTP problems
(404 unknown run, 409 busy table or wrong state, 422 refused request).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from turncal.service.plans.parts import PartError, load_part
from turncal.service.plans.profiles import (
    PROFILE_DIR,
    Profile,
    ProfileError,
    available_profiles,
    load_profile,
)
from turncal.service.plans.station_file import StationConfig
from turncal.service.station.runner import SlotRequest

PROFILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


class EngineError(Exception):
    """A request the engine refuses; the message is the detail for the caller."""


class UnknownRun(EngineError):
    def __init__(self, run_id: int) -> None:
        super().__init__(f"unknown run {run_id}")
        self.run_id = run_id


class TableBusy(EngineError):
    def __init__(self, run_id: int, status: str) -> None:
        super().__init__(f"the table is busy: run {run_id} is {status}")
        self.run_id = run_id


class InvalidState(EngineError):
    def __init__(self, run_id: int, status: str, action: str) -> None:
        super().__init__(f"cannot {action} run {run_id}: it is {status}")
        self.run_id = run_id
        self.status = status


class StartRefused(EngineError):
    def __init__(self, field: str, value: Any, reason: str) -> None:
        super().__init__(f"{field} = {value!r}: {reason}")
        self.field = field
        self.value = value


class IdempotencyConflict(EngineError):
    def __init__(self, key: str, run_id: int) -> None:
        super().__init__(f"Idempotency-Key {key!r} started run {run_id} with a different request")
        self.key = key
        self.run_id = run_id


@dataclass(frozen=True)
class StartRequest:
    """What the line asks for: units in slots, the profiles to run, lot and part number."""

    slots: list[SlotRequest]
    profiles: list[str]
    lot: str
    part: str

    def as_json(self) -> dict[str, Any]:
        return {
            "slots": [{"slot": s.slot, "serial": s.serial} for s in self.slots],
            "profiles": list(self.profiles),
            "lot": self.lot,
            "part": self.part,
        }


def load_profiles(profile_dir: Path | None, names: Sequence[str]) -> list[Profile]:
    """Profiles by name (never a path: the API must not read arbitrary files)."""
    profiles = []
    for index, name in enumerate(names):
        if not PROFILE_NAME.match(name):
            raise StartRefused(f"profiles[{index}]", name, "not a profile name")
        source = (profile_dir or PROFILE_DIR) / f"{name}.yaml"
        if not source.is_file():
            known = ", ".join(available_profiles())
            raise StartRefused(f"profiles[{index}]", name, f"unknown profile; available: {known}")
        try:
            profiles.append(load_profile(source))
        except ProfileError as error:
            raise StartRefused(f"profiles[{index}]", name, str(error)) from None
    return profiles


def check_part(part: str, parts_dir: Path | None) -> None:
    """The part number must have limits on file."""
    try:
        load_part(part, parts_dir)
    except PartError as error:
        raise StartRefused("part", part, str(error)) from None


def check_slots(station: StationConfig, requests: Sequence[SlotRequest]) -> None:
    """At least one slot; each a slot of the station, no slot or serial twice."""
    if not requests:
        raise StartRefused("slots", [], "at least one slot is needed")
    known = [slot.id for slot in station.slot]
    seen: set[int] = set()
    serials: set[str] = set()
    for index, request in enumerate(requests):
        if request.slot not in known:
            raise StartRefused(
                f"slots[{index}].slot", request.slot, f"the station has slots {known}"
            )
        if request.slot in seen:
            raise StartRefused(f"slots[{index}].slot", request.slot, "given twice")
        if request.serial in serials:
            raise StartRefused(f"slots[{index}].serial", request.serial, "given twice")
        seen.add(request.slot)
        serials.add(request.serial)
