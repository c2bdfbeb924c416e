"""A client of the turncal station service for line programs (MES, tray handlers).

``TurncalClient(url, key)`` starts runs, follows their events through lost
connections, lists runs and units page by page, fetches calibrations and
exports, and writes approved calibrations into units; refusals are the
exceptions of ``turncal.client.errors``. It needs only httpx and imports
nothing of the service.
"""

from turncal.client.errors import (
    Conflict,
    Forbidden,
    NotFound,
    Refused,
    ServiceError,
    TooManyRequests,
    TurncalError,
    Unauthorized,
)
from turncal.client.results import (
    Calibration,
    Event,
    Parameter,
    Run,
    Slot,
    Unit,
    Verdict,
    WriteReport,
)
from turncal.client.session import TurncalClient

__all__ = [
    "Calibration",
    "Conflict",
    "Event",
    "Forbidden",
    "NotFound",
    "Parameter",
    "Refused",
    "Run",
    "ServiceError",
    "Slot",
    "TooManyRequests",
    "TurncalClient",
    "TurncalError",
    "Unauthorized",
    "Unit",
    "Verdict",
    "WriteReport",
]
