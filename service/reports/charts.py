"""The report's plots as reportlab drawings: vector in the PDF, SVG in the HTML.

Sizes are in points (1/72 inch). Limits are drawn as dashed red lines, the lot
mean as a solid dark line.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence

import numpy as np
from reportlab.graphics import renderSVG
from reportlab.graphics.charts.axes import XValueAxis, YValueAxis
from reportlab.graphics.shapes import Circle, Drawing, Line, Rect, String
from reportlab.lib import colors

from turncal.service.reports.lot import ParameterSummary
from turncal.service.reports.statistics import FloatArray, ParetoBar, histogram_edges

BAR = colors.HexColor("#4a7ab5")
FAILED = colors.HexColor("#c0392b")
LIMIT = colors.HexColor("#c0392b")
MEAN = colors.HexColor("#222222")
FONT = "Helvetica"
LEFT, BOTTOM, TOP, RIGHT = 34.0, 22.0, 18.0, 8.0


def _axes(
    drawing: Drawing, x_range: tuple[float, float], y_range: tuple[float, float]
) -> tuple[XValueAxis, YValueAxis]:
    """An x and a y value axis filling the drawing inside its margins, added to it."""
    width, height = drawing.width - LEFT - RIGHT, drawing.height - BOTTOM - TOP
    x_axis, y_axis = XValueAxis(), YValueAxis()
    x_axis.setPosition(LEFT, BOTTOM, width)
    y_axis.setPosition(LEFT, BOTTOM, height)
    x_axis.maximumTicks = 6
    for axis, (low, high) in ((x_axis, x_range), (y_axis, y_range)):
        axis.valueMin, axis.valueMax = low, high
        axis.labels.fontName, axis.labels.fontSize = FONT, 6
        axis.configure([[low, high]])
    drawing.add(x_axis)
    drawing.add(y_axis)
    return x_axis, y_axis


def _title(drawing: Drawing, text: str) -> None:
    drawing.add(
        String(
            drawing.width / 2,
            drawing.height - 11,
            text,
            fontName=FONT,
            fontSize=8,
            textAnchor="middle",
        )
    )


def _vertical(
    drawing: Drawing, x: float, y_axis: YValueAxis, color: colors.Color, dashed: bool
) -> None:
    top = y_axis.scale(y_axis.valueMax)
    line = Line(x, y_axis.scale(0.0), x, top, strokeColor=color, strokeWidth=0.9)
    if dashed:
        line.strokeDashArray = [3, 2]
    drawing.add(line)


def histogram(summary: ParameterSummary, width: float = 250, height: float = 150) -> Drawing:
    """Counts of the lot's values of one parameter, with its limits and the lot mean."""
    drawing = Drawing(width, height)
    edges = histogram_edges(summary.values, summary.limits)
    counts, _ = np.histogram(summary.values, bins=edges)
    span = float(edges[-1] - edges[0])
    x_axis, y_axis = _axes(
        drawing,
        (float(edges[0]) - 0.02 * span, float(edges[-1]) + 0.02 * span),
        (0.0, max(1.0, counts.max() * 1.1)),
    )
    base = y_axis.scale(0.0)
    for count, low, high in zip(counts, edges[:-1], edges[1:], strict=True):
        if count:
            left = x_axis.scale(low)
            bar = Rect(left, base, x_axis.scale(high) - left, y_axis.scale(count) - base)
            bar.fillColor, bar.strokeColor, bar.strokeWidth = BAR, colors.white, 0.2
            drawing.add(bar)
    if summary.limits is not None:
        for value in summary.limits:
            _vertical(drawing, x_axis.scale(value), y_axis, LIMIT, dashed=True)
    _vertical(drawing, x_axis.scale(summary.capability.mean), y_axis, MEAN, dashed=False)
    _title(drawing, f"{summary.name} ({summary.unit}), n = {summary.capability.count}")
    return drawing


PARETO_BARS = 20
"""Most reasons drawn; the rest are one "other" bar (the table lists them all)."""


def pareto_chart(bars: Sequence[ParetoBar], width: float = 480) -> Drawing:
    """Failure reasons as horizontal bars, most frequent on top, with the cumulative share."""
    if len(bars) > PARETO_BARS:
        rest = bars[PARETO_BARS - 1 :]
        other = ParetoBar(
            f"{len(rest)} other reasons",
            sum(bar.count for bar in rest),
            rest[-1].cumulative_percent,
        )
        bars = [*bars[: PARETO_BARS - 1], other]
    row = 14.0
    label_width = 190.0
    drawing = Drawing(width, row * len(bars) + 26)
    longest = max(bar.count for bar in bars)
    scale = (width - label_width - 70) / longest
    for index, bar in enumerate(bars):
        y = drawing.height - 20 - row * (index + 1)
        drawing.add(
            String(label_width - 4, y + 3, bar.reason, fontName=FONT, fontSize=7, textAnchor="end")
        )
        rect = Rect(label_width, y, bar.count * scale, row - 3)
        rect.fillColor, rect.strokeColor = FAILED, None
        drawing.add(rect)
        text = f"{bar.count}  ({bar.cumulative_percent:.0f} % cumulative)"
        drawing.add(
            String(label_width + bar.count * scale + 4, y + 3, text, fontName=FONT, fontSize=7)
        )
    _title(drawing, "Failure reasons (units failing each check)")
    return drawing


def per_unit_chart(
    values: FloatArray,
    limit: float | None,
    title: str,
    width: float = 250,
    height: float = 150,
) -> Drawing:
    """One value per unit in calibration order (x: unit number), with the part's maximum."""
    drawing = Drawing(width, height)
    top = max(float(values.max()), limit or 0.0) * 1.1 or 1.0
    x_axis, y_axis = _axes(drawing, (0.0, float(len(values) + 1)), (0.0, top))
    for number, value in enumerate(values, start=1):
        over = limit is not None and value > limit
        dot = Circle(x_axis.scale(number), y_axis.scale(float(value)), 1.3)
        dot.fillColor, dot.strokeColor = (FAILED if over else BAR), None
        drawing.add(dot)
    if limit is not None:
        line = Line(
            LEFT, y_axis.scale(limit), width - RIGHT, y_axis.scale(limit), strokeColor=LIMIT
        )
        line.strokeDashArray = [3, 2]
        drawing.add(line)
    _title(drawing, title)
    return drawing


def svg_data_uri(drawing: Drawing) -> str:
    """The drawing as an SVG ``data:`` URI for an <img> (no ids shared between plots)."""
    svg = renderSVG.drawToString(drawing)
    return "data:image/svg+xml;base64," + base64.b64encode(svg.encode()).decode("ascii")
