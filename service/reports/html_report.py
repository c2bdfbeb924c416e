"""The lot report as one self-contained HTML page: styles inline, plots as SVG data URIs."""

from __future__ import annotations

from html import escape

from turncal.service.reports.charts import histogram, pareto_chart, per_unit_chart, svg_data_uri
from turncal.service.reports.lot import LotReport
from turncal.service.reports.tables import (
    TextTable,
    attention_table,
    header_fields,
    outlier_table,
    parameter_table,
    pareto_table,
    quality_series,
    quality_table,
    unit_table,
    yield_table,
)

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2rem; color: #222; }
h1 { margin-bottom: 0.2rem; } h2 { margin-top: 2rem; border-bottom: 1px solid #ccc; }
dl { display: grid; grid-template-columns: max-content auto; gap: 0.2rem 1rem; }
dt { font-weight: 600; } dd { margin: 0; }
table { border-collapse: collapse; font-size: 0.85rem; margin: 0.5rem 0; }
th, td { border: 1px solid #ddd; padding: 0.15rem 0.45rem; text-align: right; }
th { background: #f0f0f0; } td.text, td.failed, th:first-child { text-align: left; }
.plots { display: flex; flex-wrap: wrap; gap: 0.5rem; }
.plots img { width: 300px; height: 180px; } img.pareto { width: 720px; }
.failed { color: #c0392b; font-weight: 600; }
@media print { body { margin: 0.5cm; } h2 { break-before: page; } }
"""


def _cell(cell: str, text: bool) -> str:
    kind = "failed" if cell == "failed" else "text" if text else ""
    return f'<td class="{kind}">{escape(cell)}</td>' if kind else f"<td>{escape(cell)}</td>"


def _table(table: TextTable, heading: str = "h3") -> str:
    title = f"<{heading}>{escape(table.title)}</{heading}>"
    if not table.rows:
        return f"{title}<p>none</p>"
    head = "".join(f"<th>{escape(column)}</th>" for column in table.columns)
    body = "".join(
        "<tr>"
        + "".join(_cell(cell, column < table.text_columns) for column, cell in enumerate(row))
        + "</tr>"
        for row in table.rows
    )
    return f"{title}<table><tr>{head}</tr>{body}</table>"


def _image(uri: str, alt: str, kind: str = "plot") -> str:
    return f'<img class="{kind}" src="{uri}" alt="{escape(alt)}">'


def _quality_plots(report: LotReport) -> str:
    images = []
    for series in quality_series(report):
        unit = f" ({series.unit})" if series.unit else ""
        title = f"{series.name}{unit} per unit"
        chart = per_unit_chart(series.values, series.limit, title)
        images.append(_image(svg_data_uri(chart), title))
    return f'<div class="plots">{"".join(images)}</div>'


def render_html(report: LotReport) -> bytes:
    """The report as UTF-8 HTML."""
    fields = "".join(
        f"<dt>{escape(label)}</dt><dd>{escape(value)}</dd>"
        for label, value in header_fields(report)
    )
    pareto = ""
    if report.failure_reasons:
        chart = _image(
            svg_data_uri(pareto_chart(report.failure_reasons)), "failure reasons", "pareto"
        )
        pareto = f"<p>{chart}</p>{_table(pareto_table(report))}"
    histograms = "".join(
        _image(svg_data_uri(histogram(summary)), f"histogram of {summary.name}")
        for summary in report.parameters
    )
    sections = [
        f"<h1>Lot {escape(report.lot)}: calibration report</h1><dl>{fields}</dl>",
        f"{_table(yield_table(report), 'h2')}{pareto}",
        _table(attention_table(report)),
        _table(parameter_table(report), "h2"),
        "<p>Cpk uses the within-lot sigma (mean moving range of consecutive units / 1.128),"
        " Ppk the overall standard deviation; dashed red lines are the limits,"
        " the solid line the lot mean.</p>",
        f'<div class="plots">{histograms}</div>',
        f"{_table(quality_table(report), 'h2')}{_quality_plots(report)}",
        _table(outlier_table(report), "h2"),
        "<p>Robust score: (value − lot median) / (1.4826 × median absolute deviation).</p>",
        _table(unit_table(report), "h2"),
    ]
    page = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>Lot {escape(report.lot)} report</title><style>{STYLE}</style></head>"
        f"<body>{''.join(sections)}</body></html>"
    )
    return page.encode("utf-8")
