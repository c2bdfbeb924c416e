"""Temperature chamber drivers: a typed async contract and one module per controller."""

from turncal.drivers.chamber.base import (
    Chamber,
    ChamberError,
    ChamberInfo,
    ChamberState,
    ChamberTimeout,
)

__all__ = ["Chamber", "ChamberError", "ChamberInfo", "ChamberState", "ChamberTimeout"]
