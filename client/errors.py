"""The service's RFC 9457 problems as exceptions, one class per kind of answer."""

from __future__ import annotations

from typing import Any


class TurncalError(Exception):
    """A request the service refused or failed: its HTTP status and its problem document.

    ``problem`` holds every member (``type``, ``title``, ``detail``, and the
    extensions such as ``run_id`` or ``errors``); ``detail`` is the message.
    """

    def __init__(self, status: int, problem: dict[str, Any]) -> None:
        self.status = status
        self.problem = problem
        self.detail = str(problem.get("detail") or problem.get("title") or f"HTTP {status}")
        super().__init__(f"{status}: {self.detail}")

    @property
    def kind(self) -> str:
        """The problem's type without its root (``table-busy``, ``validation``, ...)."""
        return str(self.problem.get("type", "about:blank")).rsplit("/", 1)[-1]


class Unauthorized(TurncalError):
    """401: no key, or a key that is unknown or revoked."""


class Forbidden(TurncalError):
    """403: the key's role may not do this."""


class NotFound(TurncalError):
    """404: no such run, unit, version or lot."""


class Conflict(TurncalError):
    """409: the table is busy (``problem["run_id"]`` is the running run) or a state refuses."""


class Refused(TurncalError):
    """422: a field or a plan refused; ``problem["errors"]`` or ``field`` names it."""


class TooManyRequests(TurncalError):
    """429: the key holds all the event streams it may."""


class ServiceError(TurncalError):
    """5xx: the service failed or the table did not answer."""


ERRORS: dict[int, type[TurncalError]] = {
    401: Unauthorized,
    403: Forbidden,
    404: NotFound,
    409: Conflict,
    422: Refused,
    429: TooManyRequests,
}


def error_for(status: int, problem: dict[str, Any]) -> TurncalError:
    """The exception of a refused or failed answer."""
    if status >= 500:
        return ServiceError(status, problem)
    return ERRORS.get(status, TurncalError)(status, problem)
