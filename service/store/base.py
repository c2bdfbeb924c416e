"""What every group of store tables shares: the engine, one-transaction reads and writes,
and one-line errors."""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import Engine
from sqlalchemy.engine import Connection
from sqlalchemy.exc import DBAPIError, SQLAlchemyError

from turncal.service.store import schema
from turncal.service.store.schema import begin_write

PASSWORD_IN_URL = re.compile(r"(://[^/@:]*:)[^/@]*@")  # the password in a URL, hidden in messages


class StoreError(Exception):
    """A store operation failed; the message is one line and says what failed."""


class StoreBase:
    """Holds the engine; subclasses add the methods of their tables."""

    def __init__(self, engine: Engine) -> None:
        self._engine = engine

    @contextmanager
    def _read(self, action: str) -> Iterator[Connection]:
        try:
            with self._engine.connect() as conn:
                yield conn
        except SQLAlchemyError as exc:
            raise StoreError(f"cannot {action}: {reason(exc)}") from exc

    @contextmanager
    def _write(self, action: str) -> Iterator[Connection]:
        try:
            with begin_write(self._engine) as conn:
                yield conn
        except SQLAlchemyError as exc:
            raise StoreError(f"cannot {action}: {reason(exc)}{self._locked(exc)}") from exc

    def _locked(self, exc: SQLAlchemyError) -> str:
        """For a database another process kept locked: which one, and how long we waited."""
        if "database is locked" not in str(exc):
            return ""
        where = self._engine.url.database or str(self._engine.url)
        return f" ({where}, waited {schema.BUSY_TIMEOUT_MS / 1000:g} s for another process's lock)"


def reason(exc: BaseException) -> str:
    """One line explaining ``exc``, without SQLAlchemy's wrapping."""
    if isinstance(exc, DBAPIError) and exc.orig is not None:
        exc = exc.orig
    if isinstance(exc, FileExistsError):
        return f"{exc.filename} is not a directory"
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.strerror}: {exc.filename}" if exc.filename else exc.strerror
    text = str(exc.args[0]) if isinstance(exc, SQLAlchemyError) and exc.args else str(exc)
    return " ".join(text.split()) or type(exc).__name__
