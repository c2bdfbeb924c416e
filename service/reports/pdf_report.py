"""The lot report as a paginated, printable PDF (A4 landscape), plots as vector drawings.

Text in a Paragraph is reportlab markup, so names from the store are escaped;
table cells are plain text.
"""

from __future__ import annotations

import io
from html import escape
from typing import Any

from reportlab.graphics.shapes import Drawing
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4, landscape
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.pdfgen.canvas import Canvas
from reportlab.platypus import (
    Flowable,
    KeepTogether,
    LongTable,
    PageBreak,
    Paragraph,
    SimpleDocTemplate,
    Spacer,
    Table,
    TableStyle,
)

from turncal.service.reports.charts import histogram, pareto_chart, per_unit_chart
from turncal.service.reports.lot import LotReport
from turncal.service.reports.tables import (
    TextTable,
    attention_table,
    header_fields,
    moment,
    outlier_table,
    parameter_table,
    pareto_table,
    quality_series,
    quality_table,
    unit_table,
    yield_table,
)

PAGE = landscape(A4)
MARGIN = 12 * mm
STYLES = getSampleStyleSheet()
GRID = TableStyle(
    [
        ("FONT", (0, 0), (-1, -1), "Helvetica", 7),
        ("FONT", (0, 0), (-1, 0), "Helvetica-Bold", 7),
        ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee")),
        ("GRID", (0, 0), (-1, -1), 0.25, colors.HexColor("#bbbbbb")),
        ("VALIGN", (0, 0), (-1, -1), "TOP"),
        ("TOPPADDING", (0, 0), (-1, -1), 1),
        ("BOTTOMPADDING", (0, 0), (-1, -1), 1),
    ]
)
PLOTS_PER_ROW = 4
TABLE_TITLE = STYLES["Heading3"].clone("table_title", keepWithNext=1)
CELL = STYLES["BodyText"].clone("cell", fontName="Helvetica", fontSize=7, leading=8.5)


def _numbered_canvas(footer: str) -> type[Canvas]:
    """A canvas class that writes "footer · page n of N" on every page once N is known."""

    class NumberedCanvas(Canvas):  # type: ignore[misc]  # reportlab is untyped here (Any)
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._pages: list[dict[str, Any]] = []

        def showPage(self) -> None:
            self._pages.append(dict(self.__dict__))
            self._startPage()

        def save(self) -> None:
            for state in self._pages:
                self.__dict__.update(state)
                self.setFont("Helvetica", 7)
                text = f"{footer} · page {self._pageNumber} of {len(self._pages)}"
                self.drawRightString(PAGE[0] - MARGIN, 6 * mm, text)
                super().showPage()
            super().save()

    return NumberedCanvas


def _table(table: TextTable, long: bool = False) -> list[Flowable]:
    """The table's title and the table; a long one splits over pages, repeating its heading."""
    title = Paragraph(escape(table.title), TABLE_TITLE)
    if not table.rows:
        return [title, Paragraph("none", STYLES["BodyText"])]
    kind = LongTable if long else Table
    rows: list[list[Any]] = [list(row) for row in table.rows]
    widths: list[float | None] | None = None
    if table.wrapped is not None:
        column, share = table.wrapped
        widths = [None] * len(table.columns)
        widths[column] = share * (PAGE[0] - 2 * MARGIN)
        for row in rows:
            row[column] = Paragraph(escape(row[column]), CELL)
    body = kind([table.columns, *rows], colWidths=widths, repeatRows=1, hAlign="LEFT")
    body.setStyle(GRID)
    body.setStyle(TableStyle([("ALIGN", (table.text_columns, 0), (-1, -1), "RIGHT")]))
    return [title, body]


def _grid(drawings: list[Drawing]) -> Table:
    """Drawings in rows of PLOTS_PER_ROW."""
    rows = [drawings[i : i + PLOTS_PER_ROW] for i in range(0, len(drawings), PLOTS_PER_ROW)]
    rows[-1] += [""] * (PLOTS_PER_ROW - len(rows[-1]))
    grid = Table(rows, hAlign="LEFT")
    grid.setStyle(
        TableStyle([("LEFTPADDING", (0, 0), (-1, -1), 0), ("BOTTOMPADDING", (0, 0), (-1, -1), 2)])
    )
    return grid


def _header(report: LotReport) -> list[Flowable]:
    cell = STYLES["BodyText"].clone("header_cell", fontSize=8, leading=10)
    rows = [
        [Paragraph(f"<b>{escape(label)}</b>", cell), Paragraph(escape(value), cell)]
        for label, value in header_fields(report)
    ]
    table = Table(rows, colWidths=[60 * mm, PAGE[0] - 2 * MARGIN - 60 * mm], hAlign="LEFT")
    table.setStyle(
        TableStyle([("VALIGN", (0, 0), (-1, -1), "TOP"), ("BOTTOMPADDING", (0, 0), (-1, -1), 1)])
    )
    title = Paragraph(f"Lot {escape(report.lot)}: calibration report", STYLES["Title"])
    return [title, table]


def _story(report: LotReport) -> list[Flowable]:
    note = STYLES["BodyText"].clone("note", fontSize=8, leading=10)
    story: list[Flowable] = [*_header(report), Spacer(1, 4 * mm)]
    story += [KeepTogether(_table(yield_table(report)))]
    if report.failure_reasons:
        story += [
            Spacer(1, 3 * mm),
            pareto_chart(report.failure_reasons),
            *_table(pareto_table(report)),
        ]
    story += [*_table(attention_table(report), long=True), PageBreak()]
    story += _table(parameter_table(report))
    story += [
        Paragraph(
            "Cpk uses the within-lot sigma (mean moving range of consecutive units / 1.128), "
            "Ppk the overall standard deviation. Plots: dashed red lines are the limits, "
            "the solid line the lot mean.",
            note,
        ),
        PageBreak(),
        Paragraph("Parameter distributions", STYLES["Heading2"]),
        _grid([histogram(summary, 190, 125) for summary in report.parameters]),
        PageBreak(),
        Paragraph("Data quality", STYLES["Heading2"]),
    ]
    charts = [
        per_unit_chart(
            series.values, series.limit, f"{series.name} {series.unit} per unit".strip(), 190, 125
        )
        for series in quality_series(report)
    ]
    story += [*_table(quality_table(report)), _grid(charts), PageBreak()]
    story += _table(outlier_table(report), long=True)
    story += [
        Paragraph(
            "Robust score: (value - lot median) / (1.4826 x median absolute deviation).", note
        ),
        PageBreak(),
        *_table(unit_table(report), long=True),
    ]
    return story


def render_pdf(report: LotReport) -> bytes:
    """The report as PDF bytes."""
    buffer = io.BytesIO()
    document = SimpleDocTemplate(
        buffer,
        pagesize=PAGE,
        leftMargin=MARGIN,
        rightMargin=MARGIN,
        topMargin=MARGIN,
        bottomMargin=MARGIN,
        title=f"Lot {report.lot} calibration report",
        author="turncal",
        subject=f"lot {report.lot}, part {report.part}",
    )
    footer = f"turncal lot report · lot {report.lot} · generated {moment(report.generated_at)}"
    document.build(_story(report), canvasmaker=_numbered_canvas(footer))
    return buffer.getvalue()
