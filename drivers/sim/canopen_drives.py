"""Three simulated CiA 402 servo drives (one CANopen node per axis) backed by a SimBench.

Each drive is a ``canopen.LocalNode`` built from the shipped EDS
(``drivers/turntable/eds/turncal-drive.eds``): SDO server, NMT slave with heartbeat
from 0x1017, EMCY producer. The library does not wire a LocalNode's PDOs to its
object dictionary, so this module does: RPDO1 (controlword), RPDO2 (controlword,
mode, target position) and RPDO3 (controlword, mode, target velocity) drive the 402
state machine; TPDO1 (statusword, mode display) is sent on change, TPDO2 (position
actual, velocity actual) at every SYNC, sampled at the SYNC. PDOs work only in NMT
OPERATIONAL; the PDO configuration is re-read from the node's own object dictionary
at each NMT start, so a master's ``pdo.save()`` is honoured.

Units on the wire are encoder counts and counts/s (``counts_per_degree`` per axis,
also in 0x2000). A target velocity is integer counts/s and the bench gets exactly
that rate, so velocity actual equals the command at steady state. Continuous axes
report positions wrapped to [0, 360 deg) (0x607B position range limit 0 .. one
revolution), as the bench's encoders do.

Faults: a target the bench refuses (CommandRejected: beyond its position or rate
limits) puts the drive into FAULT with EMCY 0x8612 (reference limit) and stops the
axis, like a drive whose software limits reject a set-point; a latched interlock
fault (safe torque off) gives FAULT with EMCY 0x5441. ``raise_emcy`` injects any
code; ``silence`` makes a node dead (no heartbeat, PDO, EMCY or SDO reply).
``faults.drop_table_link`` silences every node; ``faults.open_interlock`` breaks the
bench's interlock string.

Threading: the network's notifier hands every received frame to the event loop
given to ``start`` (python-can's ``Notifier(loop=...)``), so all bench calls happen
on that one loop thread. Heartbeats come from python-can's periodic-send thread.
"""

from __future__ import annotations

import asyncio
import math
import struct
from collections.abc import Sequence

import can
import canopen
from canopen.pdo import PdoMap

from turncal.drivers.can_bus import open_bus
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.faults import Faults
from turncal.drivers.turntable.base import CommandRejected, InterlockFault
from turncal.drivers.turntable.canopen402 import shipped_eds

WATCH_PERIOD_S = 0.005
"""Wall seconds between two looks at the bench (target reached) and the fault settings."""

EMCY_REFERENCE_LIMIT = 0x8612
"""Set-point beyond the drive's limits (CiA 402 'reference limit')."""
EMCY_INTERLOCK = 0x5441
"""Safe torque off: the interlock string is open (device hardware, power section)."""

PROFILE_POSITION, PROFILE_VELOCITY = 1, 3
SUPPORTED_MODES = (0, PROFILE_POSITION, PROFILE_VELOCITY)

NOT_READY, SWITCH_ON_DISABLED, READY, SWITCHED_ON = "not ready", "disabled", "ready", "on"
ENABLED, QUICK_STOP, FAULT = "enabled", "quick stop", "fault"
STATE_BITS = {
    NOT_READY: 0x00,
    SWITCH_ON_DISABLED: 0x40,
    READY: 0x31,
    SWITCHED_ON: 0x33,
    ENABLED: 0x37,
    QUICK_STOP: 0x17,
    FAULT: 0x08,
}
"""Statusword bits 0-6 per state (bit 4 voltage enabled, bit 5 not quick-stopping)."""
REMOTE, TARGET_REACHED, SETPOINT_ACK = 0x200, 0x400, 0x1000
FAULT_RESET, NEW_SETPOINT, HALT = 0x80, 0x10, 0x100

NMT_OPERATIONAL = 5
NMT_RESET_NODE, NMT_ENTER_PRE_OPERATIONAL = 0x81, 0x80


def next_state(state: str, controlword: int) -> str:
    """The 402 state after ``controlword`` (device control commands; no fault reset)."""
    command = controlword & 0x0F
    if state in (FAULT, NOT_READY):
        return state
    if command & 0x02 == 0:  # disable voltage
        return SWITCH_ON_DISABLED
    if command & 0x04 == 0:  # quick stop
        return QUICK_STOP if state in (ENABLED, QUICK_STOP) else SWITCH_ON_DISABLED
    if command & 0x01 == 0:  # shutdown
        return READY
    if command & 0x08 == 0:  # switch on
        return SWITCHED_ON if state in (READY, SWITCHED_ON, ENABLED) else state
    if state in (SWITCHED_ON, QUICK_STOP, ENABLED):  # enable operation
        return ENABLED
    return state


def store(node: canopen.LocalNode, index: int, value: float, subindex: int = 0) -> None:
    """Write ``value`` into the node's own object dictionary (no SDO on the bus)."""
    variable = node.object_dictionary.get_variable(index, subindex)
    if variable is None:
        raise KeyError(f"object 0x{index:04X}:{subindex} not in the drive's EDS")
    node.set_data(index, subindex, variable.encode_raw(value))


def load(node: canopen.LocalNode, index: int, subindex: int = 0) -> int:
    """An integer object of the node's own object dictionary."""
    variable = node.object_dictionary.get_variable(index, subindex)
    if variable is None:
        raise KeyError(f"object 0x{index:04X}:{subindex} not in the drive's EDS")
    return int(variable.decode_raw(node.get_data(index, subindex)))


class _Drive:
    """One axis's drive: its LocalNode, 402 state machine and motion commands."""

    def __init__(self, owner: CanopenDrives, axis: int, node: canopen.LocalNode) -> None:
        self._owner = owner
        self._bench = owner.bench
        self.axis = axis
        self.node = node
        self.cpd = owner.counts_per_degree[axis]
        self.state = SWITCH_ON_DISABLED
        self.mode = 0
        self.controlword = 0
        self.setpoint_ack = False
        self.silenced = False
        self.error_code = 0
        self._published: tuple[int, int] | None = None
        node.add_write_callback(self._on_write)  # type: ignore[no-untyped-call]

    # ------------------------------------------------------------ wiring
    def configure_pdos(self) -> None:
        """Take the PDO layout from the node's object dictionary (EDS or master's save)."""
        self.node.tpdo.read(from_od=False)  # type: ignore[no-untyped-call]
        self.node.rpdo.read(from_od=False)  # type: ignore[no-untyped-call]
        for rpdo in self.node.rpdo.values():
            if self._on_rpdo not in rpdo.callbacks:
                rpdo.add_callback(self._on_rpdo)

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL" and not self.silenced

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        if self.silenced:
            return
        if index == 0x6040:
            self._controlword(struct.unpack("<H", data)[0])
        elif index == 0x6060:
            self._set_mode(struct.unpack("<b", data)[0])
        elif index == 0x60FF and self.mode == PROFILE_VELOCITY and self.state == ENABLED:
            self._command_rate(struct.unpack("<i", data)[0])

    def _on_rpdo(self, pdo: PdoMap) -> None:
        if not self.operational:
            return
        values = {variable.index: int(variable.raw) for variable in pdo}
        for index in (0x607A, 0x60FF):
            if index in values:
                variable = self.node.object_dictionary.get_variable(index)
                assert variable is not None
                # stored without write callbacks: the mode and controlword decide below
                self.node.data_store.setdefault(index, {})[0] = variable.encode_raw(values[index])
        was_enabled = self.state == ENABLED
        if 0x6060 in values:
            self._set_mode(values[0x6060])
        if 0x6040 in values:
            self._controlword(values[0x6040])
        velocity_mode = self.mode == PROFILE_VELOCITY and self.state == ENABLED
        if 0x60FF in values and velocity_mode and was_enabled:  # else enabling applied it
            self._command_rate(values[0x60FF])

    # ----------------------------------------------------- state machine
    def _controlword(self, controlword: int) -> None:
        previous, self.controlword = self.controlword, controlword
        if self.state == FAULT:
            if controlword & FAULT_RESET and not previous & FAULT_RESET:
                self._fault_reset()
            self.publish()
            return
        before = self.state
        self.state = next_state(before, controlword)
        if before == ENABLED and (self.state != ENABLED or controlword & HALT):
            self._bench.drive_stop(self.axis)
        if not controlword & NEW_SETPOINT:
            self.setpoint_ack = False
        if self.state == ENABLED:
            if before != ENABLED and self.mode == PROFILE_VELOCITY:
                self._command_rate(load(self.node, 0x60FF))
            rising = controlword & NEW_SETPOINT and not previous & NEW_SETPOINT
            if self.mode == PROFILE_POSITION and rising:
                self._new_setpoint()
        self.publish()

    def _set_mode(self, mode: int) -> None:
        if mode == self.mode or mode not in SUPPORTED_MODES:
            return
        self.mode = mode
        if self.state == ENABLED:
            self._bench.drive_stop(self.axis)
        self.publish()

    def _new_setpoint(self) -> None:
        self.setpoint_ack = True
        self._demand("position", load(self.node, 0x607A) / self.cpd)

    def _command_rate(self, counts_s: int) -> None:
        self._demand("rate", counts_s / self.cpd)

    def _demand(self, kind: str, value: float) -> None:
        try:
            if kind == "position":
                self._bench.drive_command(self.axis, "position", value)
            else:
                self._bench.drive_command(self.axis, "rate", value)
        except InterlockFault:
            self.enter_fault(EMCY_INTERLOCK)
        except CommandRejected:
            self.enter_fault(EMCY_REFERENCE_LIMIT)

    def enter_fault(self, code: int) -> None:
        """FAULT with EMCY ``code``; the axis ramps to rest."""
        if self.state == ENABLED:
            self._bench.drive_stop(self.axis)
        self.state, self.error_code, self.setpoint_ack = FAULT, code, False
        store(self.node, 0x603F, code)
        store(self.node, 0x1001, 0x01)
        if not self.silenced:
            self.node.emcy.send(code, 0x01)
        self.publish()

    def _fault_reset(self) -> None:
        if self._bench.interlock_fault and not self._bench.reset_interlock_fault():
            return  # the cause is still there: stay in FAULT
        self.state, self.error_code = SWITCH_ON_DISABLED, 0
        store(self.node, 0x603F, 0)
        store(self.node, 0x1001, 0)
        if not self.silenced:
            self.node.emcy.reset()

    # ---------------------------------------------------------- outputs
    def statusword(self) -> int:
        word = STATE_BITS[self.state] | REMOTE
        _, rate_deg_s, complete = self._bench.drive_reading(self.axis)
        if self.mode == PROFILE_POSITION:
            word |= (TARGET_REACHED if complete else 0) | (SETPOINT_ACK if self.setpoint_ack else 0)
        elif self.mode == PROFILE_VELOCITY:
            word |= TARGET_REACHED if complete else 0
            word |= SETPOINT_ACK if round(rate_deg_s * self.cpd) == 0 else 0
        return word

    def publish(self) -> None:
        """Store statusword and mode display; send TPDO1 when they changed."""
        word = self.statusword()
        store(self.node, 0x6041, word)
        store(self.node, 0x6061, self.mode)
        if (word, self.mode) != self._published and self.operational:
            self._published = (word, self.mode)
            self._transmit(0x6041, {0x6041: word, 0x6061: self.mode})

    def sample(self, at_s: float) -> tuple[int, int]:
        """Position and velocity actual (counts, counts/s) at sim time ``at_s``, stored."""
        encoder_deg, rate_deg_s, _ = self._bench.drive_reading(self.axis, at_s)
        position, velocity = round(encoder_deg * self.cpd), round(rate_deg_s * self.cpd)
        store(self.node, 0x6064, position)
        store(self.node, 0x606C, velocity)
        return position, velocity

    def send_sample(self, position: int, velocity: int) -> None:
        """TPDO2 with a sample taken at the SYNC."""
        if self.operational:
            self._transmit(0x6064, {0x6064: position, 0x606C: velocity})

    def _transmit(self, key: int, values: dict[int, int]) -> None:
        for tpdo in self.node.tpdo.values():
            indices = {variable.index for variable in tpdo}
            if tpdo.enabled and key in indices:
                for variable in tpdo:
                    if variable.index in values:
                        variable.raw = values[variable.index]
                tpdo.transmit()

    def entered_operational(self) -> None:
        self.configure_pdos()
        self._published = None
        self.publish()


class CanopenDrives:
    """The bench's three axes as CiA 402 nodes ``node_ids`` (outer, middle, inner) on a bus.

    ``bus_url`` as ``drivers.can_bus.open_bus`` takes it; ``counts_per_degree`` per
    axis; ``faults`` read live every ``WATCH_PERIOD_S``.
    """

    def __init__(
        self,
        bench: SimBench,
        bus_url: str,
        node_ids: Sequence[int] = (1, 2, 3),
        counts_per_degree: Sequence[float] = (10000.0,) * 3,
        faults: Faults | None = None,
    ) -> None:
        if len(node_ids) != 3 or len(counts_per_degree) != 3:
            raise ValueError("node_ids and counts_per_degree: one per axis (outer, middle, inner)")
        if len(set(node_ids)) != 3 or not all(1 <= n <= 127 for n in node_ids):
            raise ValueError(f"node_ids must be three distinct ids 1..127, got {list(node_ids)}")
        if not all(math.isfinite(c) and c > 0 for c in counts_per_degree):
            raise ValueError(f"counts_per_degree must be positive, got {list(counts_per_degree)}")
        self.bench = bench
        self.bus_url = bus_url
        self.node_ids = tuple(node_ids)
        self.counts_per_degree = tuple(float(c) for c in counts_per_degree)
        self.faults = faults or Faults()
        self.drives: list[_Drive] = []
        self._network: canopen.Network | None = None
        self._watch: asyncio.Task[None] | None = None
        self._interlock_open = False
        self._link_dropped = False

    async def start(self) -> None:
        """Connect to the bus, boot the nodes (boot-up, PRE-OPERATIONAL), start watching."""
        loop = asyncio.get_running_loop()
        bus = await asyncio.to_thread(open_bus, self.bus_url)  # socketcand connects blocking
        network = canopen.Network(bus)
        network.notifier = can.Notifier(bus, network.listeners, 0.1, loop=loop)
        self._network = network
        eds = shipped_eds()
        for axis, node_id in enumerate(self.node_ids):
            node = network.create_node(node_id, eds)
            self._configure_node(node, axis)
            drive = _Drive(self, axis, node)
            self.drives.append(drive)
            network.subscribe(0, self._nmt_watcher(drive))
            drive.configure_pdos()
            node.nmt.send_command(NMT_RESET_NODE)  # boot-up message
            node.nmt.send_command(NMT_ENTER_PRE_OPERATIONAL)
        network.subscribe(0x80, self._on_sync)
        self._watch = asyncio.create_task(self._watch_loop())

    def _configure_node(self, node: canopen.LocalNode, axis: int) -> None:
        cpd = self.counts_per_degree[axis]
        limits = self.bench.axes[axis].limits
        store(node, 0x2000, cpd)
        if limits.position_min_deg is None and limits.position_max_deg is None:
            store(node, 0x607B, round(360.0 * cpd), 2)
        store(node, 0x6081, round(limits.rate_max_deg_s * cpd))
        store(node, 0x6083, round(limits.accel_max_deg_s2 * cpd))
        store(node, 0x6084, round(limits.accel_max_deg_s2 * cpd))

    def _nmt_watcher(self, drive: _Drive) -> canopen.network.Callback:
        def on_nmt(can_id: int, data: bytearray, timestamp: float) -> None:
            if len(data) >= 2 and data[0] == 0x01 and data[1] in (0, drive.node.id):
                drive.entered_operational()

        return on_nmt

    async def stop(self) -> None:
        """Stop watching, stop the heartbeats, leave the bus (the axes keep moving)."""
        if self._watch is not None:
            self._watch.cancel()
            await asyncio.gather(self._watch, return_exceptions=True)
            self._watch = None
        for drive in self.drives:
            drive.node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
        if self._network is not None:
            network, self._network = self._network, None
            await asyncio.to_thread(network.disconnect)
        self.drives = []

    # ------------------------------------------------------ fault injection
    def raise_emcy(self, axis: int, code: int) -> None:
        """Put ``axis``'s drive (0 outer .. 2 inner) into FAULT with EMCY ``code``."""
        if not 0 < code <= 0xFFFF:
            raise ValueError(f"EMCY code must be 0x0001..0xFFFF, got {code:#x}")
        self.drives[axis].enter_fault(code)

    def silence(self, axis: int, on: bool) -> None:
        """Make ``axis``'s node dead (True) or alive again (False)."""
        drive = self.drives[axis]
        if drive.silenced == on:
            return
        drive.silenced = on
        node, network = drive.node, self._network
        assert network is not None
        if on:
            node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
            network.unsubscribe(node.sdo.rx_cobid, node.sdo.on_request)
        else:
            network.subscribe(node.sdo.rx_cobid, node.sdo.on_request)
            period_ms = load(node, 0x1017)
            if period_ms:
                node.nmt.start_heartbeat(period_ms)
            drive.publish()

    # ------------------------------------------------------------- internal
    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        # Every drive samples at the SYNC, as hardware does, before any TPDO goes out:
        # sending one drive's TPDO before sampling the next would stagger the samples.
        instant = self.bench.now()
        samples = [drive.sample(instant) for drive in self.drives]
        for drive, (position, velocity) in zip(self.drives, samples, strict=True):
            drive.send_sample(position, velocity)

    async def _watch_loop(self) -> None:
        while True:
            self._check_faults()
            for drive in self.drives:
                if self.bench.interlock_fault and drive.state != FAULT:
                    drive.enter_fault(EMCY_INTERLOCK)
                drive.publish()
            await asyncio.sleep(WATCH_PERIOD_S)

    def _check_faults(self) -> None:
        if self.faults.open_interlock != self._interlock_open:
            self._interlock_open = self.faults.open_interlock
            if self._interlock_open:
                self.bench.open_interlock_fault()
            else:
                self.bench.clear_interlock_fault()
        if self.faults.drop_table_link != self._link_dropped:
            self._link_dropped = self.faults.drop_table_link
            for axis in range(3):
                self.silence(axis, self._link_dropped)
