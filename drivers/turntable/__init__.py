"""Turntable drivers: a typed async interface and one module per protocol."""

from turncal.drivers.turntable.base import (
    AXES,
    AxesReading,
    CommandRejected,
    DriveFault,
    InterlockFault,
    LinkLost,
    TableStatus,
    Turntable,
    TurntableError,
    TurntableTimeout,
)

__all__ = [
    "AXES",
    "AxesReading",
    "CommandRejected",
    "DriveFault",
    "InterlockFault",
    "LinkLost",
    "TableStatus",
    "Turntable",
    "TurntableError",
    "TurntableTimeout",
]
