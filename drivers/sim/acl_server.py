"""Acutrol ACL subset on the simulated bench: a command line in, at most one reply line out.

- A line ends with LF (a CR before it is dropped); ``;`` joins commands into one
  message. Headers are case-insensitive; any prefix of a keyword is accepted
  (``:Demand:Position`` = ``:Dem:Pos`` = ``:D:P``). After ``;`` the parser stays in
  the subsystem of the previous command, a leading ``:`` returns to the root and
  ``*`` commands leave the path alone. Empty commands (``;;``, a trailing ``;``)
  are ignored.
- The whole line is parsed first. A command error (unknown header, wrong
  arguments, an axis not 1-3, ``ALL`` in a query, ``:U:F`` other than ``FLOAT``)
  sets ESR bit 5 (32): the line then does nothing and sends no reply.
- Set commands act together when the line has been read: the interlock closes
  (``:I:C``), then ONE bench call carries the three axes' demands, then the
  interlock opens (``:I:O``). Any refusal sets ESR bit 4 (16) and keeps the
  controller's modes and demands as they were.
- Queries are then answered in order, from one axes reading, on one line joined
  by ``;``: angles and rates with 6 decimals, ``*STB?``/``*ESR?`` as integers.
"""

from __future__ import annotations

import asyncio
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.turntable.base import AxesReading, CommandRejected, TableStatus, TurntableError

IDN = "Acutronic,Acutrol3000-SIM,0,turncal-sim"
ESR_EXECUTION_ERROR = 16
ESR_COMMAND_ERROR = 32
STB_INTERLOCK_FAULT = 1
STB_PROFILES_COMPLETE = 8
MAX_LINE_BYTES = 32 * 1024
"""Longest accepted message; a longer one is a command error."""

_TREE: dict[str, tuple[str, ...]] = {
    "UTILITY": ("FORMAT",),
    "INTERLOCK": ("CLOSE", "OPEN", "RESET"),
    "MODE": ("POSITION", "RATE", "OFF"),
    "DEMAND": ("POSITION", "RATE"),
    "READ": ("POSITION", "RATE"),
}
_COMMON = frozenset({"*IDN?", "*STB?", "*ESR?"})
_MODES = frozenset({"M:P", "M:R", "M:O"})
_MOTION = _MODES | {"D:P", "D:R"}
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_ALL_AXES = (0, 1, 2)


class _CommandError(Exception):
    """The line does not parse (ESR bit 5)."""


@dataclass(frozen=True)
class _Command:
    """A parsed command: canonical header (``D:P``, ``R:P?``, ``*STB?``), bench axes, value."""

    header: str
    axes: tuple[int, ...] = ()
    value: float = 0.0

    @property
    def is_query(self) -> bool:
        return self.header.endswith("?")


def _match(token: str, keywords: Sequence[str]) -> str:
    word = token.upper()
    found = [keyword for keyword in keywords if word and keyword.startswith(word)]
    if len(found) != 1:
        raise _CommandError(token)
    return found[0]


def _resolve(header: str, path: str | None) -> tuple[str, str]:
    """Canonical header and the subsystem it leaves as the current path."""
    keywords = header.removesuffix("?").split(":")
    if keywords[0] == "":
        keywords = keywords[1:]
    elif path is not None:
        keywords = [path, *keywords]
    if len(keywords) != 2:
        raise _CommandError(header)
    subsystem = _match(keywords[0], tuple(_TREE))
    leaf = _match(keywords[1], _TREE[subsystem])
    return f"{subsystem[0]}:{leaf[0]}{'?' if header.endswith('?') else ''}", subsystem


def _axes(text: str, axis_index: Mapping[int, int], allow_all: bool) -> tuple[int, ...]:
    if allow_all and text.upper() == "ALL":
        return _ALL_AXES
    if text.isdigit() and int(text) in axis_index:
        return (axis_index[int(text)],)
    raise _CommandError(text)


def _number(text: str) -> float:
    if not _NUMBER.fullmatch(text):
        raise _CommandError(text)
    return float(text)


def _command(header: str, args: list[str], axis_index: Mapping[int, int]) -> _Command:
    """Check the arguments of a resolved header."""
    count = len(args)
    if header == "U:F" and [arg.upper() for arg in args] == ["FLOAT"]:
        return _Command(header)
    if header == "I:R" and count <= 1:
        return _Command(header, _axes(args[0], axis_index, True) if args else ())
    if header in {"I:C", "I:O", *_MODES} and count == 1:
        return _Command(header, _axes(args[0], axis_index, True))
    if header in {"D:P", "D:R"} and count == 2:
        return _Command(header, _axes(args[0], axis_index, True), _number(args[1]))
    if header in {"R:P?", "R:R?"} and count == 1:
        return _Command(header, _axes(args[0], axis_index, False))
    raise _CommandError(header)


def _parse_line(line: str, axis_index: Mapping[int, int]) -> list[_Command]:
    """Every command of a line; ``axis_index`` maps ACL axis numbers to bench axes 0-2."""
    if len(line) > MAX_LINE_BYTES:
        raise _CommandError("message too long")
    commands = []
    path: str | None = None
    for segment in line.split(";"):
        parts = segment.split(maxsplit=1)
        if not parts:
            continue
        header = parts[0]
        args = [arg.strip() for arg in parts[1].split(",")] if len(parts) > 1 else []
        if header.startswith("*"):
            if header.upper() not in _COMMON or args:
                raise _CommandError(header)
            commands.append(_Command(header.upper()))
            continue
        name, path = _resolve(header, path)
        commands.append(_command(name, args, axis_index))
    return commands


def _fixed(value: float) -> str:
    text = f"{value:.6f}"
    return "0.000000" if text == "-0.000000" else text


def _stb(status: TableStatus) -> int:
    return (STB_INTERLOCK_FAULT if status.interlock_fault else 0) | (
        STB_PROFILES_COMPLETE if status.profiles_complete else 0
    )


class AclController:
    """The simulated Acutrol: modes, demands and ESR of the bench's 3-axis table.

    ``axes`` gives the ACL axis number of the bench's (outer, middle, inner) axes.
    Modes: P(osition), R(ate), O(ff); every axis is O while the interlock is open.
    Entering P holds the current encoder angle, entering R demands 0 deg/s. The
    bench runs all axes in one mode: after the line, any R axis means
    ``run_at`` (O axes at 0 deg/s; a P axis as well is refused), else any P axis
    means ``move_to`` (O axes hold their angle), else (all O) ``run_at(0, 0, 0)``
    if the interlock is closed; with it open, all O does nothing but a demand is
    refused. ``:I:R`` is accepted and does nothing (the bench's latch clears at
    ``:I:C``); ``:I:C`` / ``:I:O`` act on the one interlock string, whatever the axis.
    """

    def __init__(self, bench: SimBench, faults: Faults, axes: Sequence[int] = (1, 2, 3)) -> None:
        if sorted(axes) != [1, 2, 3]:
            raise ValueError(f"axes must order the ACL axes 1, 2, 3, got {tuple(axes)}")
        self._bench = bench
        self._faults = faults
        self._table = bench.turntable()
        self._axis_index = {number: index for index, number in enumerate(axes)}
        self._mode = ["O", "O", "O"]
        self._position = [0.0, 0.0, 0.0]
        self._rate = [0.0, 0.0, 0.0]
        self._esr = 0
        self._lock = asyncio.Lock()

    async def open(self) -> None:
        """Connect to the bench."""
        await self._table.connect()

    async def close(self) -> None:
        """Disconnect from the bench (the table keeps moving)."""
        await self._table.close()

    async def handle_line(self, line: str) -> str | None:
        """Execute one line; the reply line (no terminator) if it held queries."""
        async with self._lock:
            try:
                commands = _parse_line(line, self._axis_index)
            except _CommandError:
                self._esr |= ESR_COMMAND_ERROR
                return None
            sets = [command for command in commands if not command.is_query]
            if sets:
                await self._execute(sets)
            queries = [command for command in commands if command.is_query]
            return await self._answer(queries) if queries else None

    async def _execute(self, commands: list[_Command]) -> None:
        if self._faults.refuse_next_command:
            self._faults.refuse_next_command = False
            self._esr |= ESR_EXECUTION_ERROR
            return
        status = await self._table.status()
        if not status.interlock_closed:
            self._mode = ["O", "O", "O"]
        mode, position, rate = list(self._mode), list(self._position), list(self._rate)
        t = self._bench.now()
        for command in commands:
            for i in command.axes if command.header in _MOTION else ():
                if command.header == "D:P":
                    position[i] = command.value
                elif command.header == "D:R":
                    rate[i] = command.value
                else:
                    new = command.header[-1]
                    if new == "P" and mode[i] != "P":
                        position[i] = self._bench.axes[i].encoder_deg(t)
                    if new == "R" and mode[i] != "R":
                        rate[i] = 0.0
                    mode[i] = new
        headers = {command.header for command in commands}
        try:
            if "I:C" in headers:
                await self._table.close_interlock()
            if headers & _MOTION:
                closed = status.interlock_closed or "I:C" in headers
                await self._move(mode, position, rate, closed, bool(headers & {"D:P", "D:R"}))
            if "I:O" in headers:
                await self._table.open_interlock()
                mode = ["O", "O", "O"]
        except TurntableError:
            self._esr |= ESR_EXECUTION_ERROR
            return
        self._mode, self._position, self._rate = mode, position, rate

    async def _move(
        self,
        mode: list[str],
        position: list[float],
        rate: list[float],
        closed: bool,
        demanded: bool,
    ) -> None:
        """The one bench call that puts every axis's demand into effect."""
        if "R" in mode:
            if "P" in mode:
                raise CommandRejected(f"modes {mode}", "the simulated table runs one mode")
            await self._table.run_at(
                [r if m == "R" else 0.0 for m, r in zip(mode, rate, strict=True)]
            )
        elif "P" in mode:
            t = self._bench.now()
            hold = [axis.encoder_deg(t) for axis in self._bench.axes]
            await self._table.move_to(
                [p if m == "P" else h for m, p, h in zip(mode, position, hold, strict=True)]
            )
        elif closed:
            await self._table.run_at([0.0, 0.0, 0.0])
        elif demanded:
            raise CommandRejected("demand", "interlock open")

    async def _answer(self, queries: list[_Command]) -> str:
        reading: AxesReading = await self._table.read_axes()
        status = await self._table.status()
        answers = []
        for query in queries:
            if query.header == "*IDN?":
                answers.append(IDN)
            elif query.header == "*STB?":
                answers.append(str(_stb(status)))
            elif query.header == "*ESR?":
                answers.append(str(self._esr))
                self._esr = 0
            elif query.header == "R:P?":
                answers.append(_fixed(reading.position_deg[query.axes[0]]))
            else:
                answers.append(_fixed(reading.rate_deg_s[query.axes[0]]))
        return ";".join(answers)


class AclConnection:
    """One client's byte stream: splits lines, discards them while the table stalls."""

    def __init__(self, controller: AclController, faults: Faults) -> None:
        self._controller = controller
        self._faults = faults
        self._buffer = bytearray()

    async def feed(self, data: bytes) -> bytes:
        """Handle every complete line in ``data``; the reply bytes (LF-terminated lines)."""
        self._buffer += data
        lines = []
        while (end := self._buffer.find(b"\n")) >= 0:
            lines.append(bytes(self._buffer[:end]).removesuffix(b"\r"))
            del self._buffer[: end + 1]
        if len(self._buffer) > MAX_LINE_BYTES:
            lines.append(bytes(self._buffer))
            self._buffer.clear()
        replies = []
        for line in lines:
            if self._faults.stall_table:
                continue
            reply = await self._controller.handle_line(line.decode("latin-1"))
            if reply is not None:
                replies.append(reply + "\n")
        return "".join(replies).encode("latin-1")
