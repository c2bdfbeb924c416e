"""What the station service is asked to do, checked, and the ways the engine refuses.

Each refusal names what was wrong; the API maps them to HTTP problems
(404 unknown run, 409 busy table or a move the run lifecycle does not have,
422 refused request).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from turncal.service.plans.parts import PartError, PartLimits
from turncal.service.plans.profiles import Profile, ProfileError
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import StationConfig
from turncal.service.store.runs import SlotRequest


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
    """The run's state does not allow what was asked (a move the lifecycle does not have)."""

    def __init__(self, run_id: int, status: str, action: str) -> None:
        super().__init__(f"cannot {action} run {run_id}: it is {status}")
        self.run_id = run_id
        self.status = status


class StartRefused(EngineError):
    def __init__(self, field: str, value: Any, reason: str) -> None:
        super().__init__(f"{field} = {value!r}: {reason}")
        self.field = field
        self.value = value


class WriteRefused(EngineError):
    """A calibration that may not be written into this unit (not approved, another unit in
    the slot, a unit that takes no user calibration)."""


class IdempotencyConflict(EngineError):
    def __init__(self, key: str, run_id: int) -> None:
        super().__init__(f"Idempotency-Key {key!r} started run {run_id} with a different request")
        self.key = key
        self.run_id = run_id


def load_profiles(search: SearchPath, names: Sequence[str]) -> list[Profile]:
    """Profiles by name along the station's search path (never a path)."""
    profiles = []
    for index, name in enumerate(names):
        try:
            profiles.append(search.profile(name))
        except ProfileError as error:
            raise StartRefused(f"profiles[{index}]", name, str(error)) from None
    return profiles


def check_part(part: str, search: SearchPath) -> PartLimits:
    """The part number's limits file, which must be valid and on the search path."""
    try:
        return search.part(part)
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
