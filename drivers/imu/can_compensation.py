"""A CAN IMU whose DBC also describes its user compensation: read, write, save.

Besides ``can_imu``'s messages, such a DBC has (found by name, ``COMPENSATION_SIGNALS``):

- ``CompensationSet`` (host to unit): Triad (0 accelerometer, 1 gyro), Element (0..8 the
  matrix C row-major, 9..11 the bias B), Value (IEEE float): the unit puts the value into
  effect and answers with its CompensationValue;
- ``CompensationValue`` (unit to host): Triad, Element, Source (0 in effect, 1 saved), Value;
- ``Command`` choices ReadCompensation (the unit answers with its 24 values in effect) and
  SaveCompensation (it saves them and answers with the 24 saved values).

A triad's output is ``C (raw - B)``. ``can_imu_unit`` builds this driver for such a DBC
and a plain ``CanImu`` otherwise.
"""

from __future__ import annotations

import threading
from typing import Any, cast

from turncal.drivers.imu.base import ImuError, ImuTimeout
from turncal.drivers.imu.can_imu import CanImu, ImuDbc, load_imu_dbc
from turncal.drivers.imu.compensation import TRIADS, Compensation, Triad

COMPENSATION_SIGNALS: dict[str, tuple[str, ...]] = {
    "CompensationSet": ("Triad", "Element", "Value"),
    "CompensationValue": ("Triad", "Element", "Source", "Value"),
}
COMPENSATION_COMMANDS = ("ReadCompensation", "SaveCompensation")
IN_EFFECT, SAVED = 0, 1
ECHO_TOLERANCE = 1e-6
"""How far (relative) a value the unit answers may be from the one written (float32)."""

Key = tuple[int, int, int]
"""(source, triad index, element) of one value."""


def takes_compensation(dbc: ImuDbc) -> bool:
    """True when the DBC describes the compensation messages, signals and commands."""
    names = {message.name: message for message in dbc.database.messages}
    for name, signals in COMPENSATION_SIGNALS.items():
        message = names.get(name)
        if message is None or not set(signals) <= {s.name for s in message.signals}:
            return False
    choices: dict[int, object] = dict(names["Command"].get_signal_by_name("Command").choices or {})
    return set(COMPENSATION_COMMANDS) <= {str(choice) for choice in choices.values()}


def can_imu_unit(bus_url: str, node: int, timeout_s: float, dbc_path: str | None = None) -> CanImu:
    """The driver for the unit at ``node``: with compensation when its DBC describes it."""
    if takes_compensation(load_imu_dbc(dbc_path)):
        return CompensatedCanImu(bus_url, node, timeout_s, dbc_path)
    return CanImu(bus_url, node, timeout_s, dbc_path)


class CompensatedCanImu(CanImu):
    """``CanImu`` with the ``CompensatedImu`` methods; each waits ``timeout_s`` at most."""

    def __init__(
        self, bus_url: str, node: int, timeout_s: float, dbc_path: str | None = None
    ) -> None:
        super().__init__(bus_url, node, timeout_s, dbc_path)
        if not takes_compensation(self.dbc):
            raise ImuError(f"DBC {self.dbc.path}: no compensation messages {COMPENSATION_SIGNALS}")
        self._value_message = self.dbc.message("CompensationValue")
        self._values: dict[Key, float] = {}
        self._values_lock = threading.Lock()
        value_id = self.dbc.frame_id("CompensationValue", node)
        self._side_routes[value_id] = self._on_value

    async def read_compensation(self, triad: Triad) -> Compensation:
        """The triad's 12 values in effect (Command ReadCompensation)."""
        values = await self._command_values("ReadCompensation", IN_EFFECT)
        return values[triad]

    async def write_compensation(self, triad: Triad, compensation: Compensation) -> None:
        """Each of the 12 values as a CompensationSet; each answer must carry it."""
        index = TRIADS.index(triad)
        for element, value in enumerate(compensation.values.tolist()):
            key = (IN_EFFECT, index, element)
            self._forget([key])
            self._send("CompensationSet", {"Triad": index, "Element": element, "Value": value})
            held = await self._await_values([key], f"the echo of {triad} element {element}")
            if abs(held[key] - value) > ECHO_TOLERANCE * max(1.0, abs(value)):
                raise ImuError(
                    f"{self._name}: {triad} element {element} written {value!r}, "
                    f"the unit holds {held[key]!r}"
                )

    async def save_compensation(self) -> None:
        """Command SaveCompensation; the 24 saved values must be those in effect."""
        in_effect = await self._command_values("ReadCompensation", IN_EFFECT)
        saved = await self._command_values("SaveCompensation", SAVED)
        for triad in TRIADS:
            if saved[triad].largest_difference(in_effect[triad]) > ECHO_TOLERANCE:
                raise ImuError(
                    f"{self._name}: saved {triad} compensation {saved[triad].values.tolist()} "
                    f"is not the one in effect {in_effect[triad].values.tolist()}"
                )

    async def _command_values(self, command: str, source: int) -> dict[Triad, Compensation]:
        keys = [(source, index, element) for index in range(2) for element in range(12)]
        self._forget(keys)
        self._send("Command", {"Command": self.dbc.command_value(command), "RateHz": 0})
        held = await self._await_values(keys, f"the 24 values answering {command}")
        return {
            triad: Compensation.of_values([held[(source, index, e)] for e in range(12)])
            for index, triad in enumerate(TRIADS)
        }

    async def _await_values(self, keys: list[Key], what: str) -> dict[Key, float]:
        def arrived() -> bool:
            with self._values_lock:
                return all(key in self._values for key in keys)

        if not await self._wait(arrived, self.timeout_s):
            raise ImuTimeout(f"{self._name}: no {what} within {self.timeout_s:g} s")
        with self._values_lock:
            return {key: self._values[key] for key in keys}

    def _forget(self, keys: list[Key]) -> None:
        with self._values_lock:
            for key in keys:
                self._values.pop(key, None)

    def _on_value(self, data: bytes) -> bool:
        """A CompensationValue frame (reader thread); malformed ones are ignored."""
        if len(data) != self._value_message.length:
            return False
        decoded = cast(dict[str, Any], self._value_message.decode(data, decode_choices=False))
        key = (int(decoded["Source"]), int(decoded["Triad"]), int(decoded["Element"]))
        with self._values_lock:
            self._values[key] = float(decoded["Value"])
        return True
