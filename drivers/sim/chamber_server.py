"""The simulated Watlow F4T: its SCPI subset (``drivers/chamber/watlow_f4t.py``) over a
line-based byte stream, answering from the bench's ``ThermalChamber``.

Queries answer one line (CR LF); set commands answer nothing, as the controller
does. Values keep one decimal. An unknown command or a value that is not a
number is ignored (no reply: the driver's read-back notices). ``Faults``:
``chamber_input_error`` makes ``ERROR?`` answer ``ERROR`` and the process value
read -999.9 (an open thermocouple).
"""

from __future__ import annotations

from collections.abc import Callable

from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.thermal import ThermalChamber

IDENTITY = "Watlow Electric,F4T,SIM-F4T-0001,SIM-1.0"
LOOP = ":SOURCE:CLOOP1:"
OPEN_SENSOR_C = -999.9


class F4tSession:
    """One client of the simulated controller; ``feed`` bytes, then take the replies."""

    def __init__(self, bench: SimBench, chamber: ThermalChamber, faults: Faults) -> None:
        self._bench, self._chamber, self._faults = bench, chamber, faults
        self._buffer = bytearray()
        self._units = "C"
        self._ramp_action = "OFF"
        self._ramp_scale = "MINUTES"
        self._ramp_rate = 1.0

    def feed(self, data: bytes) -> bytes:
        """Bytes from the host; the replies to the lines they complete."""
        self._buffer += data
        replies = b""
        while (end := self._buffer.find(b"\n")) >= 0:
            line = self._buffer[:end].decode("ascii", "replace").strip()
            del self._buffer[: end + 1]
            reply = self._handle(line) if line else None
            if reply is not None:
                replies += reply.encode("ascii") + b"\r\n"
        return replies

    def _handle(self, line: str) -> str | None:
        header, _, argument = line.partition(" ")
        header, argument = header.upper(), argument.strip().upper()
        chamber = self._chamber
        now = self._bench.now()
        queries: dict[str, Callable[[], str]] = {
            "*IDN?": lambda: IDENTITY,
            ":UNIT:TEMPERATURE?": lambda: self._units,
            LOOP + "PVALUE?": lambda: self._process_value(now),
            LOOP + "SPOINT?": lambda: f"{chamber.setpoint_c:.1f}",
            LOOP + "ERROR?": lambda: "ERROR" if self._faults.chamber_input_error else "NONE",
            LOOP + "RACTION?": lambda: self._ramp_action,
            LOOP + "RSCALE?": lambda: self._ramp_scale,
            LOOP + "RRATE?": lambda: f"{self._ramp_rate:.1f}",
            ":OUTPUT1:STATE?": lambda: "ON" if chamber.conditioning else "OFF",
        }
        if header in queries:
            return queries[header]()
        if header == ":UNIT:TEMPERATURE" and argument in ("C", "F"):
            self._units = argument
        elif header == LOOP + "RACTION" and argument in ("OFF", "SETPOINT", "STARTUP", "BOTH"):
            self._ramp_action = argument
            self._apply(now, chamber.setpoint_c, chamber.conditioning)
        elif header == LOOP + "RSCALE" and argument in ("MINUTES", "HOURS"):
            self._ramp_scale = argument
        elif header == LOOP + "RRATE" and (rate := _number(argument)) is not None and rate > 0:
            self._ramp_rate = round(rate, 1)
        elif header == LOOP + "SPOINT" and (setpoint := _number(argument)) is not None:
            self._apply(now, round(setpoint, 1), chamber.conditioning)
        elif header == ":OUTPUT1:STATE" and argument in ("ON", "OFF"):
            self._apply(now, chamber.setpoint_c, argument == "ON")
        return None

    def _apply(self, now: float, setpoint_c: float, on: bool) -> None:
        ramping = self._ramp_action in ("SETPOINT", "BOTH")
        per_minute = self._ramp_rate if self._ramp_scale == "MINUTES" else self._ramp_rate / 60.0
        self._chamber.command(now, setpoint_c, per_minute if ramping else None, on)

    def _process_value(self, now: float) -> str:
        if self._faults.chamber_input_error:
            return f"{OPEN_SENSOR_C:.1f}"
        return f"{self._chamber.air_c(now):.1f}"


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if -1000.0 < value < 1000.0 else None
