"""Logs as JSON lines, one object per record, for a log collector (``serve --log-format json``).

Every line has ``at`` (UTC ISO-8601, ms), ``level``, ``logger`` and ``message``; an
access-log line also ``client``, ``method``, ``path`` and ``status``; a failure
``error`` (its traceback).
"""

from __future__ import annotations

import json
import logging
from datetime import UTC, datetime
from typing import Any


class JsonLines(logging.Formatter):
    """A ``logging`` formatter: each record as one JSON object on one line."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "at": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        arguments = record.args
        if record.name == "uvicorn.access" and isinstance(arguments, tuple) and len(arguments) == 5:
            client, method, path, _, status = arguments
            entry |= {"client": client, "method": method, "path": path, "status": status}
        if record.exc_info:
            entry["error"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)
