"""A 3-axis turntable of three CiA 402 servo drives on CANopen (one node per axis).

Mastered with ``canopen`` (``BaseNode402`` per node) over a python-can bus named by URL
(``drivers.can_bus.open_bus``). PDO layout (the shipped EDS, written to every node at
connect): RPDO1 controlword; RPDO2 controlword + mode + target position (PP);
RPDO3 controlword + mode + target velocity (PV), all event-driven (transmission type
255, so the library sends them at once); TPDO1 statusword + mode display on change;
TPDO2 position actual + velocity actual at every SYNC, so one SYNC reads all axes at
one instant. Positions are counts / ``counts_per_degree`` (deg; continuous axes wrap
within [0, 360) by the drive's position range limit), rates counts/s / cpd (deg/s).

Supervision: every node produces a heartbeat every ``heartbeat_ms``; one older than
``HEARTBEAT_LOST_PERIODS`` periods makes the next call raise ``LinkLost`` (the node or
its bus is silent: reconnecting may bring it back); an NMT state other than
OPERATIONAL raises ``DriveFault``, and so does an EMCY (once, with its code and
meaning).

Threading: canopen's blocking calls (SDO, the 402 state walk) run in worker threads;
frames arrive on python-can's notifier thread and are handed to the event loop of
``connect``. Call every method from that loop.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable, Sequence
from importlib.resources import as_file, files
from typing import TypeVar

import can
import canopen
from canopen.emcy import EmcyError
from canopen.pdo import PdoMap
from canopen.profiles.p402 import BaseNode402, State402
from canopen.sdo.base import SdoVariable
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from turncal.drivers.can_bus import CanUrlError, open_bus_within
from turncal.drivers.turntable.base import (
    AXES,
    AxesReading,
    AxisMode,
    CommandRejected,
    DriveFault,
    LinkLost,
    TableStatus,
    TurntableError,
    TurntableTimeout,
)

T = TypeVar("T")

HEARTBEAT_LOST_PERIODS = 3.0
"""Heartbeat periods without a heartbeat after which a node counts as lost."""
POLL_S = 0.001
"""Wall seconds between two looks at the cached statuswords."""
STANDSTILL_DEG_S = 0.01
"""Velocity actual (deg/s) below which an axis counts as at rest."""
STOP_POLL_S = 0.01
"""Wall seconds between two readings while waiting for the axes to come to rest."""

EMCY_MEANINGS = {
    0x1000: "generic error",
    0x2310: "continuous over-current",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4210: "excess temperature (device)",
    0x5441: "safe torque off: interlock string open",
    0x6320: "parameter error",
    0x7305: "incremental encoder fault",
    0x8130: "life guard or heartbeat error",
    0x8611: "following error",
    0x8612: "reference limit: set-point beyond the drive's limits",
    0xFF00: "device specific",
}

CW_DISABLE_VOLTAGE, CW_QUICK_STOP, CW_ENABLE, CW_NEW_SETPOINT, CW_HALT = (
    0x00,
    0x02,
    0x0F,
    0x10,
    0x100,
)
SW_TARGET_REACHED, SW_SETPOINT_ACK = 0x400, 0x1000
MODE_PP, MODE_PV = 1, 3
INT32 = (-(1 << 31), (1 << 31) - 1)


def shipped_eds() -> str:
    """Path of the EDS shipped with this package (``eds/turncal-drive.eds``)."""
    resource = files("turncal.drivers.turntable.eds") / "turncal-drive.eds"
    with as_file(resource) as path:
        return str(path)


def emcy_meaning(code: int) -> str:
    """Text for an EMCY code: the table above, else the CiA 301 error class."""
    if code in EMCY_MEANINGS:
        return EMCY_MEANINGS[code]
    description: str = EmcyError(code, 0, b"", 0.0).get_desc()
    return description or "unknown error"


def state_of(statusword: int) -> str:
    """The CiA 402 state a statusword shows (canopen's names)."""
    for state, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return state
    return "UNKNOWN"


def sdo_read(node: BaseNode402, index: int, subindex: int = 0) -> float:
    """One object of ``node`` by SDO upload (blocking)."""
    entry = node.sdo[index]
    variable = entry if isinstance(entry, SdoVariable) else entry[subindex]
    value = variable.raw
    if not isinstance(value, int | float):
        raise TypeError(f"0x{index:04X}:{subindex} is not a number: {value!r}")
    return value


def sdo_write(node: BaseNode402, index: int, value: int) -> None:
    """Write one object of ``node`` by SDO download (blocking)."""
    entry = node.sdo[index]
    if not isinstance(entry, SdoVariable):
        raise TypeError(f"0x{index:04X} is not a variable")
    entry.raw = value


class _Axis:
    """What the notifier thread learns about one node; read under ``lock``."""

    def __init__(self, name: str, node: BaseNode402) -> None:
        self.name = name
        self.node = node
        self.lock = threading.Lock()
        self.heartbeat_at: float | None = None
        self.nmt_state: int | None = None
        self.emcy: tuple[int, str] | None = None
        self.statusword = 0
        self.mode = 0
        self.status_updates = 0
        """TPDO1s received: an SDO read older than the latest TPDO1 must not replace it."""

    @property
    def label(self) -> str:
        return f"{self.name} axis (node {self.node.id})"


class Cia402Turntable:
    """``drivers.turntable.Turntable`` over three CiA 402 nodes (outer, middle, inner)."""

    def __init__(
        self,
        bus_url: str,
        node_ids: Sequence[int] = (1, 2, 3),
        counts_per_degree: Sequence[float] = (10000.0,) * 3,
        timeout_s: float = 1.0,
        eds_path: str | None = None,
        heartbeat_ms: int = 100,
        stop_timeout_s: float = 10.0,
    ) -> None:
        if not (timeout_s > 0.0 and stop_timeout_s > 0.0):
            raise ValueError(
                f"timeout_s and stop_timeout_s must be positive, got {timeout_s}, {stop_timeout_s}"
            )
        if len(node_ids) != 3 or len(set(node_ids)) != 3:
            raise ValueError(f"node_ids: three distinct node ids, got {list(node_ids)}")
        if len(counts_per_degree) != 3 or not all(
            math.isfinite(c) and c > 0 for c in counts_per_degree
        ):
            raise ValueError(f"counts_per_degree: three positive values, got {counts_per_degree}")
        if not 1 <= heartbeat_ms <= 0xFFFF:
            raise ValueError(f"heartbeat_ms must be 1..65535, got {heartbeat_ms}")
        self.bus_url = bus_url
        self.node_ids = tuple(node_ids)
        self.counts_per_degree = tuple(float(c) for c in counts_per_degree)
        self.timeout_s = timeout_s
        self.stop_timeout_s = stop_timeout_s
        self.eds_path = eds_path or shipped_eds()
        self.heartbeat_ms = heartbeat_ms
        self.last_start_skew_s: float | None = None
        """Host seconds between the first and the last start frame of the last move/run."""
        self._network: canopen.Network | None = None
        self._axes: list[_Axis] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pending: dict[int, asyncio.Future[tuple[int, int, float]]] = {}

    # ------------------------------------------------------------ link
    async def connect(self) -> None:
        """Join the bus, configure PDOs and heartbeats (PRE-OPERATIONAL), start the nodes."""
        self._loop = asyncio.get_running_loop()
        try:
            bus = await open_bus_within(self.bus_url, self.timeout_s)
        except (CanUrlError, OSError, can.CanError) as error:
            raise TurntableError(f"cannot open CAN bus {self.bus_url}: {error}") from error
        network = canopen.Network(bus)
        network.connect()
        self._network = network
        self._axes = []
        for name, node_id in zip(AXES, self.node_ids, strict=True):
            node = BaseNode402(node_id, self.eds_path)  # type: ignore[no-untyped-call]
            network.add_node(node)
            self._axes.append(_Axis(name, node))
        await self._each(self._configure)
        for axis in self._axes:
            axis.node.nmt.state = "OPERATIONAL"
        await self._wait(lambda a: a.nmt_state == 5, "did not report OPERATIONAL in its heartbeat")

    def _configure(self, axis: _Axis) -> None:
        node = axis.node
        node.sdo.RESPONSE_TIMEOUT = self.timeout_s
        node.TIMEOUT_SWITCH_STATE_FINAL = self.timeout_s
        node.TIMEOUT_SWITCH_STATE_SINGLE = self.timeout_s / 2
        node.nmt.state = "PRE-OPERATIONAL"
        node.tpdo.read(from_od=True)  # type: ignore[no-untyped-call]
        node.rpdo.read(from_od=True)  # type: ignore[no-untyped-call]
        for rpdo in node.rpdo.values():
            rpdo.trans_type = 255
        node.pdo.save()  # type: ignore[no-untyped-call]
        if 0x2000 in node.object_dictionary:
            reported = sdo_read(node, 0x2000)
            expected = self.counts_per_degree[AXES.index(axis.name)]
            if not math.isclose(reported, expected, rel_tol=1e-6):
                raise CommandRejected(
                    f"connect {axis.label}",
                    f"drive has {reported} counts per degree, configured {expected}",
                )
        node.setup_402_state_machine(read_pdos=False)  # type: ignore[no-untyped-call]
        node.tpdo[1].add_callback(lambda pdo: self._on_status(axis, pdo))
        node.tpdo[2].add_callback(lambda pdo: self._on_position(axis, pdo))
        node.nmt.add_heartbeat_callback(lambda state: self._on_heartbeat(axis, state))
        node.emcy.add_callback(lambda entry: self._on_emcy(axis, entry))
        word, mode = int(sdo_read(node, 0x6041)), int(sdo_read(node, 0x6061))
        with axis.lock:
            axis.statusword, axis.mode = word, mode
        node.tpdo_values[0x6041], node.tpdo_values[0x6061] = word, mode
        sdo_write(node, 0x1017, self.heartbeat_ms)

    async def close(self) -> None:
        """Leave the bus; the drives keep doing what they were doing."""
        network, self._network = self._network, None
        if network is not None:
            await asyncio.to_thread(network.disconnect)

    async def identify(self) -> str:
        """Identity objects (0x1018) of the three nodes."""
        self._check()

        def identity(axis: _Axis) -> str:
            vendor, product, revision, serial = (
                int(sdo_read(axis.node, 0x1018, i)) for i in (1, 2, 3, 4)
            )
            return (
                f"{axis.name} node {axis.node.id}: vendor 0x{vendor:08X} product 0x{product:08X}"
                f" revision 0x{revision:08X} serial {serial}"
            )

        return "; ".join(await self._each(identity))

    # ------------------------------------------------------- interlock
    async def close_interlock(self) -> None:
        """Fault reset where needed, then every node to OPERATION ENABLED."""
        self._check(emcy=False)
        for axis in self._axes:
            with axis.lock:
                axis.emcy = None

        def enable(axis: _Axis) -> None:
            node = axis.node
            sdo_write(node, 0x60FF, 0)  # a node left in PV would resume its old velocity
            if state_of(self._statusword(axis)) == "FAULT":
                node.controlword = CW_DISABLE_VOLTAGE  # so the fault reset bit rises
            try:
                node.state = "OPERATION ENABLED"
            except RuntimeError:
                if state_of(self._statusword(axis)) == "FAULT":
                    code = int(sdo_read(node, 0x603F))
                    raise DriveFault(
                        axis.name, f"fault reset refused: {emcy_meaning(code)}", code
                    ) from None
                raise TurntableTimeout(
                    f"{axis.label} not OPERATION ENABLED within {self.timeout_s} s"
                    f" (statusword 0x{self._statusword(axis):04X})"
                ) from None

        await self._each(enable)

    async def open_interlock(self) -> None:
        """Halt every axis, then disable voltage (SWITCH ON DISABLED) on every node."""
        await self._shut_down(CW_ENABLE | CW_HALT)

    async def safe_stop(self) -> None:
        """Quick stop every axis (to rest), then disable voltage on every node."""
        await self._shut_down(CW_QUICK_STOP)

    async def _shut_down(self, first: int) -> None:
        """``first`` (halt or quick stop) on every node, wait for rest, disable voltage.

        Disabling the voltage of a turning axis would let it coast, so the power
        stages go off only once every axis is at rest (or ``stop_timeout_s`` has
        passed, which is then reported). Every node gets every command whatever
        another node did; the first problem is raised at the end.
        """
        problems: list[TurntableError] = []
        self._send_all(first, problems)
        deadline = time.monotonic() + self.stop_timeout_s
        while True:
            try:
                reading = await self.read_axes()
            except TurntableError as error:
                problems.append(error)
                break
            rates = zip(AXES, reading.rate_deg_s, strict=True)
            moving = [name for name, rate in rates if abs(rate) > STANDSTILL_DEG_S]
            if not moving:
                break
            if time.monotonic() > deadline:
                problems.append(
                    TurntableTimeout(
                        f"{', '.join(moving)} axes still turning {self.stop_timeout_s} s after "
                        "the stop command; disabling the drives anyway"
                    )
                )
                break
            await asyncio.sleep(STOP_POLL_S)
        self._send_all(CW_DISABLE_VOLTAGE, problems)
        try:
            await self._wait(
                lambda a: state_of(a.statusword) in ("SWITCH ON DISABLED", "FAULT"),
                "did not reach SWITCH ON DISABLED",
            )
        except TurntableError as error:
            problems.append(error)
        try:
            self._check()
        except TurntableError as error:
            problems.insert(0, error)
        if problems:
            raise problems[0]

    def _send_all(self, controlword: int, problems: list[TurntableError]) -> None:
        """``controlword`` to every node; a failure is noted and the next node still served."""
        for axis in self._axes:
            try:
                self._send(axis, 1, {0x6040: controlword})
            except Exception as error:  # do our best on every node
                problems.append(TurntableError(f"{axis.label}: controlword not sent: {error}"))

    # ---------------------------------------------------------- motion
    async def move_to(self, position_deg: Sequence[float]) -> None:
        """PP on every node: targets (deg) and new set-point frames back to back."""
        counts = self._counts("move_to", position_deg)
        self._require_enabled("move_to", position_deg)
        self._start(
            2, [{0x6040: CW_ENABLE | CW_NEW_SETPOINT, 0x6060: MODE_PP, 0x607A: c} for c in counts]
        )
        await self._wait(
            lambda a: a.statusword & SW_SETPOINT_ACK != 0 and a.mode == MODE_PP,
            "did not acknowledge the set-point",
        )
        for axis in self._axes:
            self._send(axis, 1, {0x6040: CW_ENABLE})
        await self._wait(
            lambda a: a.statusword & SW_SETPOINT_ACK == 0, "did not clear set-point acknowledge"
        )

    async def run_at(self, rate_deg_s: Sequence[float]) -> None:
        """PV on every node: target velocities (deg/s, as integer counts/s) back to back."""
        counts = self._counts("run_at", rate_deg_s)
        self._require_enabled("run_at", rate_deg_s)
        self._start(3, [{0x6040: CW_ENABLE, 0x6060: MODE_PV, 0x60FF: c} for c in counts])

        def confirm(axis: _Axis) -> None:  # an SDO round trip: the RPDO has been applied
            with axis.lock:
                updates = axis.status_updates
            word, mode = int(sdo_read(axis.node, 0x6041)), int(sdo_read(axis.node, 0x6061))
            with axis.lock:
                if axis.status_updates == updates:  # else a TPDO1 is newer than this read
                    axis.statusword, axis.mode = word, mode

        await self._each(confirm)
        for axis in self._axes:
            if axis.mode != MODE_PV:
                raise CommandRejected(f"run_at {list(rate_deg_s)}", f"{axis.label} not in PV")

    def _counts(self, name: str, values: Sequence[float]) -> list[int]:
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise CommandRejected(f"{name} {list(values)}", "needs 3 finite values")
        counts = [round(v * cpd) for v, cpd in zip(values, self.counts_per_degree, strict=True)]
        for axis, count in zip(AXES, counts, strict=True):
            if not INT32[0] <= count <= INT32[1]:
                raise CommandRejected(f"{name} {list(values)}", f"{axis} axis beyond 32 bits")
        return counts

    def _require_enabled(self, name: str, values: Sequence[float]) -> None:
        self._check()
        for axis in self._axes:
            state = state_of(self._statusword(axis))
            if state != "OPERATION ENABLED":
                raise CommandRejected(f"{name} {list(values)}", f"{axis.label} is {state}")

    def _start(self, rpdo: int, values: list[dict[int, int]]) -> None:
        """One RPDO per node, back to back; records the skew between first and last."""
        times = []
        for axis, frame in zip(self._axes, values, strict=True):
            self._send(axis, rpdo, frame)
            times.append(time.monotonic())
        self.last_start_skew_s = times[-1] - times[0]

    # --------------------------------------------------------- reading
    async def read_axes(self) -> AxesReading:
        """One SYNC; every node's TPDO2 sampled at it. host_time_s is the SYNC send time."""
        self._check()
        network = self._link()
        loop = asyncio.get_running_loop()
        self._pending = {i: loop.create_future() for i in range(3)}
        sent = time.monotonic()
        network.sync.transmit()
        try:
            async with asyncio.timeout(self.timeout_s):
                replies = [await self._pending[i] for i in range(3)]
        except TimeoutError:
            missing = [  # the future awaited when the time ran out was cancelled
                self._axes[i].label
                for i, f in self._pending.items()
                if f.cancelled() or not f.done()
            ]
            raise TurntableTimeout(
                f"no position (TPDO2) within {self.timeout_s} s of SYNC from {', '.join(missing)}"
            ) from None
        finally:
            self._pending = {}
        positions = [
            c / cpd for (c, _, _), cpd in zip(replies, self.counts_per_degree, strict=True)
        ]
        rates = [v / cpd for (_, v, _), cpd in zip(replies, self.counts_per_degree, strict=True)]
        return AxesReading(
            host_time_s=sent,
            position_deg=(positions[0], positions[1], positions[2]),
            rate_deg_s=(rates[0], rates[1], rates[2]),
            round_trip_s=max(t for _, _, t in replies) - sent,
            axis_time_s=(sent, sent, sent),
        )

    async def status(self) -> TableStatus:
        """From the latest statuswords: enabled, faulted, target reached, mode per axis."""
        self._check()
        await asyncio.sleep(0)
        words = [self._statusword(a) for a in self._axes]
        states = [state_of(w) for w in words]
        modes: list[AxisMode] = []
        for axis, state in zip(self._axes, states, strict=True):
            mode: AxisMode = "off"
            if state == "OPERATION ENABLED":
                mode = {MODE_PP: "position", MODE_PV: "rate"}.get(axis.mode, "off")  # type: ignore[assignment]
            modes.append(mode)
        return TableStatus(
            interlock_closed=all(s == "OPERATION ENABLED" for s in states),
            interlock_fault=any(s in ("FAULT", "FAULT REACTION ACTIVE") for s in states),
            profiles_complete=all(w & SW_TARGET_REACHED for w in words),
            mode=(modes[0], modes[1], modes[2]),
        )

    # ------------------------------------------------------ notifier side
    def _on_status(self, axis: _Axis, pdo: PdoMap) -> None:
        values = {variable.index: int(variable.raw) for variable in pdo}
        with axis.lock:
            axis.statusword = values.get(0x6041, axis.statusword)
            axis.mode = values.get(0x6061, axis.mode)
            axis.status_updates += 1

    def _on_position(self, axis: _Axis, pdo: PdoMap) -> None:
        values = {variable.index: int(variable.raw) for variable in pdo}
        reply = (values.get(0x6064, 0), values.get(0x606C, 0), time.monotonic())
        if self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._deliver, AXES.index(axis.name), reply)

    def _deliver(self, index: int, reply: tuple[int, int, float]) -> None:
        future = self._pending.get(index)
        if future is not None and not future.done():
            future.set_result(reply)

    def _on_heartbeat(self, axis: _Axis, state: int) -> None:
        with axis.lock:
            axis.heartbeat_at, axis.nmt_state = time.monotonic(), state

    def _on_emcy(self, axis: _Axis, entry: EmcyError) -> None:
        with axis.lock:
            axis.emcy = None if entry.code & 0xFF00 == 0 else (entry.code, emcy_meaning(entry.code))

    # --------------------------------------------------------- helpers
    def _link(self) -> canopen.Network:
        if self._network is None:
            raise TurntableError("CANopen turntable not connected")
        return self._network

    def _check(self, emcy: bool = True) -> None:
        """Raise LinkLost for a lost heartbeat, DriveFault for a node not OPERATIONAL or a
        new EMCY."""
        self._link()
        now, limit = time.monotonic(), HEARTBEAT_LOST_PERIODS * self.heartbeat_ms / 1000.0
        for axis in self._axes:
            with axis.lock:
                seen, state, fault = axis.heartbeat_at, axis.nmt_state, axis.emcy
            if emcy and fault is not None:  # reported once, before a lost heartbeat hides it
                with axis.lock:
                    axis.emcy = None
                raise DriveFault(axis.name, f"EMCY from node {axis.node.id}: {fault[1]}", fault[0])
            if seen is None or now - seen > limit:
                age = "none received" if seen is None else f"last {now - seen:.3f} s ago"
                raise LinkLost(f"{axis.label}: heartbeat lost from node {axis.node.id} ({age})")
            if state != 5:
                raise DriveFault(
                    axis.name, f"node {axis.node.id} in NMT state 0x{state:02X}, not OPERATIONAL"
                )

    def _statusword(self, axis: _Axis) -> int:
        with axis.lock:
            return axis.statusword

    def _send(self, axis: _Axis, rpdo: int, values: dict[int, int]) -> None:
        pdo = axis.node.rpdo[rpdo]
        for variable in pdo:
            if variable.index in values:
                variable.raw = values[variable.index]
        pdo.transmit()

    async def _wait(self, done: Callable[[_Axis], bool], failure: str) -> None:
        """Poll the cached node data until ``done`` on every axis; a fault or timeout raises."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            waiting = []
            for axis in self._axes:
                with axis.lock:
                    ok, fault = done(axis), axis.emcy
                if fault is not None and not ok:
                    self._check()
                if not ok:
                    waiting.append(axis)
            if not waiting:
                return
            if time.monotonic() > deadline:
                raise TurntableTimeout(
                    f"{', '.join(a.label for a in waiting)} {failure} within {self.timeout_s} s"
                )
            await asyncio.sleep(POLL_S)

    async def _each(self, work: Callable[[_Axis], T]) -> list[T]:
        """``work`` on every axis in parallel worker threads; SDO failures name the node."""

        def guarded(axis: _Axis) -> T:
            try:
                return work(axis)
            except SdoCommunicationError as error:
                raise TurntableTimeout(f"{axis.label}: no SDO reply ({error})") from None
            except SdoAbortedError as error:
                raise CommandRejected(f"SDO to {axis.label}", str(error)) from None

        self._link()
        results = await asyncio.gather(
            *(asyncio.to_thread(guarded, axis) for axis in self._axes), return_exceptions=True
        )
        for result in results:
            if isinstance(result, BaseException):
                raise result
        return results  # type: ignore[return-value]
