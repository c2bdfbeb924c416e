"""A Watlow F4T controller (as in TestEquity chambers) over its SCPI commands on TCP.

The command subset is the one TestEquity publishes for its F4T chambers (one
control loop, no cascade): ``*IDN?``; ``:UNIT:TEMPERATURE C`` (the units of the
communication); ``:SOURCE:CLOOP1:PVALUE?`` (air temperature), ``SPOINT?`` and
``SPOINT <value>``, ``ERROR?`` (``ERROR`` or ``NONE``: the sensor input);
``RACTION OFF|SETPOINT``, ``RSCALE MINUTES``, ``RRATE?`` and ``RRATE <value>``
(ramping at a rate per minute on a set point change); ``:OUTPUT1:STATE ON|OFF``
and ``STATE?`` (the event output that enables conditioning on TestEquity
chambers). A set command has no reply: each is checked by reading it back.
Lines end with LF; replies may end with CR LF.
"""

from __future__ import annotations

import asyncio
import math
import time

from turncal.drivers.chamber.base import ChamberError, ChamberInfo, ChamberState, ChamberTimeout
from turncal.drivers.link import ByteLink, LinkError, LinkTimeout

LOOP = ":SOURCE:CLOOP1"
ENABLE_OUTPUT = ":OUTPUT1:STATE"
READBACK_TOLERANCE_C = 0.05
"""How far a read-back set point or ramp may be from the one written (the controller
keeps one decimal)."""
SETPOINT_RANGE_C = (-100.0, 200.0)
"""Set points the driver sends at all; the station's own limits are narrower."""


class WatlowF4t:
    """The controller at ``url`` (``socket://HOST:5025`` or any pyserial URL); each exchange
    waits ``timeout_s`` (s) at most."""

    def __init__(self, url: str, timeout_s: float = 2.0) -> None:
        self.url = url
        self.timeout_s = timeout_s
        self._link = ByteLink(url)
        self._lock = asyncio.Lock()

    async def connect(self) -> None:
        """Open the link; communication in degC."""
        try:
            await self._link.open(self.timeout_s)
        except LinkError as error:
            raise ChamberError(f"chamber {self.url}: {error}") from None
        await self._set(":UNIT:TEMPERATURE C", ":UNIT:TEMPERATURE?", "C")

    async def identify(self) -> ChamberInfo:
        """``*IDN?``: maker, model, serial, firmware."""
        fields = [field.strip() for field in (await self._query("*IDN?")).split(",")]
        if len(fields) < 3:
            raise ChamberError(f"chamber {self.url}: *IDN? answered {','.join(fields)!r}")
        return ChamberInfo(f"{fields[0]} {fields[1]}", fields[2], ",".join(fields[3:]))

    async def state(self) -> ChamberState:
        """Process value, set point, ramp, output and input error, one query each."""
        temperature = await self._number(f"{LOOP}:PVALUE?")
        setpoint = await self._number(f"{LOOP}:SPOINT?")
        action = (await self._query(f"{LOOP}:RACTION?")).upper()
        rate = await self._number(f"{LOOP}:RRATE?") if action != "OFF" else None
        output = await self._choice(f"{ENABLE_OUTPUT}?", ("ON", "OFF"))
        error = await self._choice(f"{LOOP}:ERROR?", ("ERROR", "NONE"))
        return ChamberState(temperature, setpoint, rate, output == "ON", error == "ERROR")

    async def set_temperature(self, setpoint_c: float, ramp_c_per_min: float | None) -> None:
        """Ramp (or not), then the set point, then the output on; each read back."""
        low, high = SETPOINT_RANGE_C
        if not (math.isfinite(setpoint_c) and low <= setpoint_c <= high):
            raise ChamberError(f"chamber set point {setpoint_c!r} degC is outside [{low}, {high}]")
        if ramp_c_per_min is None:
            await self._set(f"{LOOP}:RACTION OFF", f"{LOOP}:RACTION?", "OFF")
        else:
            if not (math.isfinite(ramp_c_per_min) and ramp_c_per_min > 0.0):
                raise ChamberError(f"chamber ramp {ramp_c_per_min!r} degC/min must be > 0")
            await self._set(f"{LOOP}:RSCALE MINUTES", f"{LOOP}:RSCALE?", "MINUTES")
            await self._set_number(f"{LOOP}:RRATE", ramp_c_per_min)
            await self._set(f"{LOOP}:RACTION SETPOINT", f"{LOOP}:RACTION?", "SETPOINT")
        await self._set_number(f"{LOOP}:SPOINT", setpoint_c)
        await self._set(f"{ENABLE_OUTPUT} ON", f"{ENABLE_OUTPUT}?", "ON")

    async def safe_state(self) -> None:
        """Output off first (conditioning stops), then no ramp; both tried, each read back,
        the first failure raised."""
        failure: ChamberError | None = None
        for command, query, expected in (
            (f"{ENABLE_OUTPUT} OFF", f"{ENABLE_OUTPUT}?", "OFF"),
            (f"{LOOP}:RACTION OFF", f"{LOOP}:RACTION?", "OFF"),
        ):
            try:
                await self._set(command, query, expected)
            except ChamberError as error:
                failure = failure or error
        if failure is not None:
            raise failure

    async def close(self) -> None:
        """Close the link."""
        await self._link.close()

    async def _set(self, command: str, query: str, expected: str) -> None:
        await self._send(command)
        answer = (await self._query(query)).upper()
        if answer != expected:
            raise ChamberError(f"chamber {self.url}: after {command!r}, {query} is {answer!r}")

    async def _set_number(self, header: str, value: float) -> None:
        await self._send(f"{header} {value:.1f}")
        held = await self._number(f"{header}?")
        if abs(held - value) > READBACK_TOLERANCE_C:
            raise ChamberError(
                f"chamber {self.url}: {header} written {value:.1f}, read back {held:g}"
            )

    async def _number(self, query: str) -> float:
        text = await self._query(query)
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ChamberError(f"chamber {self.url}: {query} answered {text!r}, not a number")
        return value

    async def _choice(self, query: str, choices: tuple[str, ...]) -> str:
        text = (await self._query(query)).upper()
        if text not in choices:
            raise ChamberError(f"chamber {self.url}: {query} answered {text!r}, not {choices}")
        return text

    async def _send(self, line: str) -> None:
        async with self._lock:
            try:
                self._link.pending()  # stale replies are dropped; a lost link is raised
                await self._link.write(line.encode("ascii") + b"\n")
            except LinkError as error:
                raise ChamberError(f"chamber {self.url}: {line!r}: {error}") from None

    async def _query(self, query: str) -> str:
        """Send ``query`` and read its reply line."""
        async with self._lock:
            buffer = b""
            try:
                self._link.pending()
                await self._link.write(query.encode("ascii") + b"\n")
                deadline = time.monotonic() + self.timeout_s
                while b"\n" not in buffer:
                    chunk = await self._link.read(max(deadline - time.monotonic(), 0.0))
                    buffer += chunk.data
            except LinkTimeout:
                raise ChamberTimeout(
                    f"chamber {self.url}: no reply to {query!r} within {self.timeout_s:g} s"
                ) from None
            except LinkError as error:
                raise ChamberError(f"chamber {self.url}: {query!r}: {error}") from None
            return buffer.split(b"\n", 1)[0].decode("ascii", "replace").strip()
