"""Acutrol ACL (Acutronic ACUTROL3000 / ACT2000) turntable driver over any pyserial URL.

Line framing as on GPIB: a command line ends with LF; only queries reply, with
one line (CR LF accepted) whose answers are joined by ``;``. Commands joined by
``;`` in one line take effect in the same control frame, so all three axes are
always demanded, and read, in one line. Every set command line is followed by
``*ESR?`` so that a refusal names the command that caused it. The TCP variant
that prefixes every reply with an error code and a length is not supported.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from turncal.drivers.link import ByteLink, LinkError, LinkTimeout, SerialSettings
from turncal.drivers.turntable.base import (
    AxesReading,
    AxisMode,
    CommandRejected,
    LinkLost,
    TableStatus,
    TurntableError,
    TurntableTimeout,
    demand_triple,
)

STB_INTERLOCK_FAULT = 1 << 0
STB_PROFILES_COMPLETE = 1 << 3
ESR_EXECUTION_ERROR = 1 << 4
ESR_COMMAND_ERROR = 1 << 5

_OFF: tuple[AxisMode, AxisMode, AxisMode] = ("off", "off", "off")
_MODE_HEADER: dict[AxisMode, str] = {"position": ":M:P", "rate": ":M:R"}


@dataclass(frozen=True)
class _Reply:
    """One reply line, the host time its query was written and its last chunk arrived."""

    text: str
    sent_s: float
    arrived_s: float


def _parse_int(reply: str, query: str) -> int:
    try:
        return int(reply)
    except ValueError:
        raise TurntableError(f"malformed reply to {query!r}: {reply!r}") from None


class AclTurntable:
    """``drivers.turntable.Turntable`` over ACL.

    ``axes`` are the controller's axis numbers of (outer, middle, inner). The
    interlock state and the axis modes are tracked from the commands sent (ACL
    subset has no query for them); ``"off"`` means "not known to be in position
    or rate mode", so the mode line is sent again before the next demand.
    """

    def __init__(
        self,
        url: str,
        axes: tuple[int, int, int] = (1, 2, 3),
        timeout_s: float = 2.0,
        settings: SerialSettings | None = None,
    ) -> None:
        if len(set(axes)) != 3 or any(axis < 1 for axis in axes):
            raise ValueError(f"axes must be three different ACL axis numbers, got {axes}")
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self.url = url
        self.axes = axes
        self.timeout_s = timeout_s
        self._link = ByteLink(url, settings)
        self._lock = asyncio.Lock()
        self._lost: str | None = None
        self._interlock_closed = False
        self._modes = _OFF

    # ------------------------------------------------------------ Turntable
    async def connect(self) -> None:
        """Open the link and select ASCII float replies (``:U:F FLOAT``)."""
        try:
            await self._link.open(self.timeout_s)
        except LinkError as error:
            raise TurntableError(str(error)) from None
        self._lost = None
        self._interlock_closed = False
        self._modes = _OFF
        try:
            await self._command(":U:F FLOAT")
        except BaseException:
            await self._link.close()
            raise

    async def identify(self) -> str:
        """The ``*IDN?`` reply."""
        return (await self._query("*IDN?")).text

    async def close_interlock(self) -> None:
        """Reset latched faults (``:I:R``), then close the interlock on all axes."""
        self._modes = _OFF
        await self._command(":I:R")
        await self._command(self._line(":I:C"))
        self._interlock_closed = True

    async def open_interlock(self) -> None:
        """Open the interlock (orderly servo shutdown) on all axes."""
        self._modes = _OFF
        await self._command(self._line(":I:O"))
        self._interlock_closed = False

    async def move_to(self, position_deg: Sequence[float]) -> None:
        """Position mode if needed, then the three angles (deg) in one line."""
        await self._demand("position", ":D:P", demand_triple(position_deg, "move_to"))

    async def run_at(self, rate_deg_s: Sequence[float]) -> None:
        """Rate mode if needed, then the three rates (deg/s) in one line."""
        await self._demand("rate", ":D:R", demand_triple(rate_deg_s, "run_at"))

    async def read_axes(self) -> AxesReading:
        """Positions and rates in one query; the time is the midpoint of query and reply."""
        query = f"{self._line(':R:P?')};{self._line(':R:R?')}"
        reply = await self._query(query)
        try:
            values = [float(field) for field in reply.text.split(";")]
        except ValueError:
            values = []
        if len(values) != 6 or not all(math.isfinite(v) for v in values):
            raise TurntableError(f"malformed reply to {query!r}: {reply.text!r}")
        return AxesReading(
            host_time_s=0.5 * (reply.sent_s + reply.arrived_s),
            round_trip_s=reply.arrived_s - reply.sent_s,
            position_deg=(values[0], values[1], values[2]),
            rate_deg_s=(values[3], values[4], values[5]),
        )

    async def status(self) -> TableStatus:
        """``*STB?`` bits, with the tracked interlock state and modes (a fault clears both)."""
        stb = _parse_int((await self._query("*STB?")).text, "*STB?")
        fault = bool(stb & STB_INTERLOCK_FAULT)
        if fault:
            self._interlock_closed = False
            self._modes = _OFF
        return TableStatus(
            interlock_closed=self._interlock_closed,
            interlock_fault=fault,
            profiles_complete=bool(stb & STB_PROFILES_COMPLETE),
            mode=self._modes,
        )

    async def safe_stop(self) -> None:
        """``:M:O ALL`` then open the interlock; both are tried, the first failure is raised."""
        failure: TurntableError | None = None
        try:
            await self._command(":M:O ALL")
        except TurntableError as error:
            failure = error
        try:
            await self.open_interlock()
        except TurntableError as error:
            failure = failure or error
        if failure is not None:
            raise failure

    async def close(self) -> None:
        """Close the link; the table keeps doing what it was doing."""
        await self._link.close()

    # ------------------------------------------------------------- internal
    def _line(self, header: str, values: Sequence[float] | None = None) -> str:
        """``':I:C'`` -> ``':I:C 1;C 2;C 3'``; with values ``':D:P 1,v1;P 2,v2;P 3,v3'``."""
        subsystem, _, leaf = header.rpartition(":")
        if values is None:
            args = [str(axis) for axis in self.axes]
        else:
            args = [f"{axis},{v:.6f}" for axis, v in zip(self.axes, values, strict=True)]
        return f"{subsystem}:" + ";".join(f"{leaf} {arg}" for arg in args)

    async def _demand(
        self, mode: AxisMode, header: str, values: tuple[float, float, float]
    ) -> None:
        if self._modes != (mode, mode, mode):
            self._modes = _OFF
            await self._command(self._line(_MODE_HEADER[mode]))
            self._modes = (mode, mode, mode)
        await self._command(self._line(header, values))

    async def _query(self, query: str) -> _Reply:
        async with self._lock:
            return await self._ask(query)

    async def _command(self, line: str) -> None:
        """Send a set command line and check ``*ESR?``; a refusal names ``line``."""
        async with self._lock:
            reply = await self._ask("*ESR?", after=line)
        esr = _parse_int(reply.text, "*ESR?")
        if esr & ESR_COMMAND_ERROR:
            raise CommandRejected(line, f"command error (ESR={esr})")
        if esr & ESR_EXECUTION_ERROR:
            raise CommandRejected(line, f"execution error (ESR={esr})")

    async def _ask(self, query: str, after: str | None = None) -> _Reply:
        """Write ``query`` (after the set command line ``after``) and read its reply line.

        Both lines go in one write: a second small write would wait for the
        first one's TCP acknowledgement (Nagle), about 40 ms per set command.
        """
        if self._lost is not None:
            raise LinkLost(f"link lost: {self._lost}")
        if not self._link.is_open:
            raise LinkLost(f"{self.url}: not connected")
        data = query if after is None else f"{after}\n{query}"
        buffer = b""
        try:
            # pending() rather than discard_input(): a lost link must not be swallowed.
            self._link.pending()
            sent = arrived = time.monotonic()
            await self._link.write(data.encode("ascii") + b"\n")
            while b"\n" not in buffer:
                remaining = sent + self.timeout_s - time.monotonic()
                chunk = await self._link.read(max(remaining, 0.0))
                buffer += chunk.data
                arrived = chunk.host_time_s
        except LinkTimeout:
            what = repr(query) if after is None else f"{query!r} after {after!r}"
            raise TurntableTimeout(f"no reply to {what} within {self.timeout_s:g} s") from None
        except LinkError as error:
            raise self._lose(error) from None
        text = buffer.split(b"\n", 1)[0].decode("ascii", "replace").strip()
        return _Reply(text, sent, arrived)

    def _lose(self, error: LinkError) -> LinkLost:
        """Remember that the link is gone: every later exchange fails at once."""
        self._lost = str(error)
        return LinkLost(f"link lost: {error}")
