"""A lot's report in one of the formats: build the content once, render it."""

from __future__ import annotations

from collections.abc import Callable

from turncal.service.plans.search_path import SearchPath
from turncal.service.reports import ReportFormat
from turncal.service.reports.csv_report import render_csv
from turncal.service.reports.html_report import render_html
from turncal.service.reports.lot import LotReport, build_lot_report
from turncal.service.reports.pdf_report import render_pdf
from turncal.service.store import Store

RENDERERS: dict[str, Callable[[LotReport], bytes]] = {
    "html": render_html,
    "pdf": render_pdf,
    "csv": render_csv,
}


def lot_report(
    store: Store,
    lot: str,
    report_format: ReportFormat,
    include_superseded: bool = False,
    search: SearchPath | None = None,
) -> bytes:
    """The lot's report in ``report_format``; LotReportError when there is nothing to report."""
    return RENDERERS[report_format](build_lot_report(store, lot, include_superseded, search))
