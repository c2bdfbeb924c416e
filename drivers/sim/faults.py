"""Fault settings shared by the protocol simulators; change any field at any time."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Faults:
    """What the simulated links and table do wrong (the servers read these live).

    - ``corrupt_fraction``: probability per IMU frame of flipping one payload byte
      (framing intact, so the frame fails its checksum/CRC); rng seeded by
      ``(seed, slot)``.
    - ``drop_imu_link`` / ``drop_table_link``: the servers close their clients and
      close every new connection at once until the flag is cleared; a pty stays
      open but reads and writes nothing.
    - ``stall_table``: ACL connections stay open but every line is discarded.
    - ``stall_imu``: IMU connections stay open but no frame is sent (the samples
      of that time are lost, as from a device that stopped streaming).
    - ``open_interlock``: True breaks the bench's interlock string
      (``open_interlock_fault``); False removes the cause, and the latch clears
      at the next ``:I:C``.
    - ``corrupt_burst``: the next that many IMU frames of every slot are corrupted
      (as ``corrupt_fraction``); each server counts its own slot's down.
    - ``jump_imu_counter``: from the next frame on, the IMU packet counters (Xsens
      PacketCounter) run that many samples ahead (a negative value: behind) while
      the sample clock goes on, as after a unit's counter glitch; each server
      jumps once per value set, and clearing it keeps the counter where it is.
    - ``refuse_next_command``: the next ACL line holding a set command is refused
      with ESR bit 4; the server clears the flag when it uses it.
    - ``drop_chamber_link``: as ``drop_table_link``, for the chamber's controller.
    - ``chamber_input_error``: the chamber's air sensor reads open (``ERROR?`` says
      ERROR, the process value -999.9).
    """

    corrupt_fraction: float = 0.0
    drop_imu_link: bool = False
    drop_table_link: bool = False
    stall_table: bool = False
    stall_imu: bool = False
    open_interlock: bool = False
    drop_chamber_link: bool = False
    chamber_input_error: bool = False
    refuse_next_command: bool = False
    corrupt_burst: int = 0
    jump_imu_counter: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.corrupt_fraction <= 1.0:
            raise ValueError(f"corrupt_fraction must be in [0, 1], got {self.corrupt_fraction}")
