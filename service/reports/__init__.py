"""Batch reports per IMU lot: one content model (lot.py) rendered as HTML, PDF or CSV.

This package's top level stays light (no plotting or PDF imports), so that the
command line can name the formats without loading the renderers.
"""

from __future__ import annotations

import re
from typing import Literal

ReportFormat = Literal["html", "pdf", "csv"]
MEDIA_TYPES: dict[str, str] = {
    "html": "text/html; charset=utf-8",
    "pdf": "application/pdf",
    "csv": "text/csv; charset=utf-8",
}


def report_filename(lot: str, report_format: ReportFormat) -> str:
    """``report-<lot>.<format>``, with characters unsafe in a file name replaced by ``_``."""
    return f"report-{re.sub(r'[^0-9A-Za-z_.-]', '_', lot)}.{report_format}"
