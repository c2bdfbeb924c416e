"""The rendered lot reports (PDF, HTML, CSV) read back with independent tools.

The PDF goes through poppler (pdftotext, pdfinfo, pdftoppm), the HTML through
html.parser and xml.etree, the CSV through csv.DictReader. Expected numbers come
from the simulated lot's stored records, converted to report units here and
summarised with the ``statistics`` module.
"""

import csv
import dataclasses
import io
import math
import os
import re
import shutil
import statistics
import subprocess
import xml.etree.ElementTree as ET
from base64 import b64decode
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from turncal.service.calibration.records import ParameterEstimate
from turncal.service.reports import ReportFormat, report_filename
from turncal.service.reports.render import lot_report
from turncal.service.sim.lot import PART, SimulatedUnit, add_simulated_lot
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

MG = 9.80665e-3  # m/s^2
DEG_PER_HOUR = math.pi / 180 / 3600  # rad/s
AXES = "xyz"
NAMES = [
    *(f"{triad}.b.{axis}" for triad in ("accel", "gyro") for axis in AXES),
    *(f"{triad}.K.{row}{col}" for triad in ("accel", "gyro") for row in AXES for col in AXES),
]

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
DOCS = Path(__file__).resolve().parents[3] / "docs"
LOT = "L-RENDER"
COUNT = 120
UNCALIBRATED = 2
SEED = 7077
# Unit index -> overrides in report units, all beyond SIM-IMU's limits (60 mg, 4500 deg/h,
# 12 mrad). The simulated truths lie about 6 sigma inside every interval, so no other unit fails.
OVERRIDES: dict[int, dict[str, float]] = {
    5: {"accel.b.y": 75.0},
    40: {"gyro.K.xy": -20.0},
    77: {"accel.b.y": -70.0, "gyro.b.z": 5000.0},
}
BAR_COLOUR = np.array([0x4A, 0x7A, 0xB5])
COLOUR_TOLERANCE = 8  # per channel, out of 255
RESOLUTION_DPI = 50
# A histogram's plot area on the PDF page (190 x 125 pt drawing less its axis margins).
HISTOGRAM_PLOT_PT2 = (190 - 34 - 8) * (125 - 22 - 18)
# Bars of a bell-shaped lot fill tens of percent of that area; ask for a twentieth.
BAR_SHARE = 0.05
PPM_HEADER = re.compile(rb"P6\s+(\d+)\s+(\d+)\s+(\d+)\s")
FORMATS: tuple[ReportFormat, ...] = ("html", "pdf", "csv")


def unit_of(name: str) -> str:
    triad, kind, axes = name.split(".")
    if kind == "b":
        return "mg" if triad == "accel" else "deg/h"
    return "ppm" if axes[0] == axes[1] else "mrad"


def in_report_units(name: str, si: float, sigma: bool = False) -> float:
    """An SI estimate (or its sigma) in report units; K diagonal estimates in ppm of K - 1."""
    triad, kind, axes = name.split(".")
    if kind == "b":
        return si / (MG if triad == "accel" else DEG_PER_HOUR)
    if axes[0] == axes[1]:
        return (si if sigma else si - 1.0) * 1e6
    return si * 1e3


def printed_tolerance(text: str) -> float:
    """Half a unit in the last digit of a printed number (fixed point or with an exponent)."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 0.5 * 10.0 ** (int(exponent or 0) - decimals)


def assert_printed(text: str, expected: float, what: str) -> None:
    slack = printed_tolerance(text) + 1e-9 * abs(expected)
    assert abs(float(text) - expected) <= slack, f"{what}: printed {text}, computed {expected!r}"


def tool(name: str) -> str:
    """The path of a poppler tool; the test fails (never skips) without it."""
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed: the PDF report tests need poppler-utils")
    return found


@dataclass(frozen=True)
class SimulatedLot:
    store: Store
    units: list[SimulatedUnit]

    def calibrated(self) -> list[SimulatedUnit]:
        return [unit for unit in self.units if unit.record is not None]

    def values(self, name: str) -> list[float]:
        """The stored estimates of ``name`` in report units, one per calibrated unit."""
        return [
            in_report_units(name, unit.record.params[name].estimate)
            for unit in self.units
            if unit.record is not None
        ]


@pytest.fixture(scope="module")
def lot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatedLot]:
    store = Store.open(tmp_path_factory.mktemp("render") / "lot.sqlite")
    units = add_simulated_lot(
        store, LOT, count=COUNT, seed=SEED, out_of_limits=OVERRIDES, uncalibrated=UNCALIBRATED
    )
    yield SimulatedLot(store, units)
    store.close()


# -- PDF ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RenderedPdf:
    path: Path
    pages: list[str]  # pdftotext -layout, one text per page
    page_count: int  # as pdfinfo reads it

    def page_with(self, pattern: str) -> int:
        """The number (from 1) of the first page with a line matching ``pattern``."""
        for number, text in enumerate(self.pages, start=1):
            if re.search(pattern, text, re.MULTILINE):
                return number
        raise AssertionError(f"no page of the PDF matches {pattern!r}")


@pytest.fixture(scope="module")
def pdf(lot: SimulatedLot, tmp_path_factory: pytest.TempPathFactory) -> RenderedPdf:
    path = tmp_path_factory.mktemp("pdf") / "report.pdf"
    path.write_bytes(lot_report(lot.store, LOT, "pdf"))
    text = subprocess.run(
        [tool("pdftotext"), "-layout", str(path), "-"], capture_output=True, text=True, check=True
    ).stdout
    pages = text.split("\f")
    if pages and not pages[-1].strip():
        pages.pop()
    info = subprocess.run(
        [tool("pdfinfo"), str(path)], capture_output=True, text=True, check=True
    ).stdout
    found = re.search(r"^Pages:\s+(\d+)\s*$", info, re.MULTILINE)
    assert found, info
    return RenderedPdf(path, pages, int(found.group(1)))


def page_pixels(pdf: RenderedPdf, page: int, folder: Path) -> np.ndarray:
    """One page rasterised by pdftoppm as a (height, width, 3) array of 8-bit RGB."""
    root = folder / f"page-{page}"
    pages = ["-f", str(page), "-l", str(page), "-singlefile"]
    subprocess.run(
        [tool("pdftoppm"), *pages, "-r", str(RESOLUTION_DPI), str(pdf.path), str(root)], check=True
    )
    data = root.with_suffix(".ppm").read_bytes()
    header = PPM_HEADER.match(data)
    assert header, data[:40]
    width, height, maximum = (int(group) for group in header.groups())
    assert maximum == 255
    pixels = np.frombuffer(data, dtype=np.uint8, offset=header.end())
    assert pixels.size == width * height * 3
    return pixels.reshape(height, width, 3)


def bar_pixels(pixels: np.ndarray) -> int:
    distance = np.abs(pixels.astype(np.int64) - BAR_COLOUR).max(axis=2)
    return int(np.sum(distance <= COLOUR_TOLERANCE))


def test_the_pdf_names_the_lot_and_gives_its_yield(pdf: RenderedPdf) -> None:
    assert f"Lot {LOT}: calibration report" in pdf.pages[0]
    lines = pdf.pages[0].splitlines()
    start = next(n for n, line in enumerate(lines) if line.strip() == "Yield")
    end = next(n for n in range(start + 2, len(lines)) if not lines[n].strip())
    shown = [
        re.fullmatch(r"\s*(\D+?)\s+(\d+)\s+[\d.]+ %\s*", line) for line in lines[start + 2 : end]
    ]
    counts = {row.group(1): int(row.group(2)) for row in shown if row}
    assert len(counts) == len(shown), lines[start:end]
    assert {status: units for status, units in counts.items() if units} == {
        "units": COUNT,
        "passed": COUNT - len(OVERRIDES) - UNCALIBRATED,
        "failed": len(OVERRIDES),
        "not calibrated": UNCALIBRATED,
    }


def test_the_pdf_parameter_table_has_every_parameter_and_its_mean(
    lot: SimulatedLot, pdf: RenderedPdf
) -> None:
    text = "\n".join(pdf.pages)
    assert re.search(r"^\s*Parameters\s*$", text, re.MULTILINE), "no Parameters table"
    for name in NAMES:
        rows = re.findall(
            rf"^\s*{re.escape(name)}\s+{re.escape(unit_of(name))}\s+(\d+)\s+(\S+)\s",
            text,
            re.MULTILINE,
        )
        assert len(rows) == 1, f"{name}: {rows}"
        count, mean = rows[0]
        values = lot.values(name)
        assert int(count) == len(values) == COUNT - UNCALIBRATED
        assert_printed(mean, statistics.fmean(values), f"mean of {name}")


def test_the_pdf_gives_the_failure_reasons_of_the_pushed_units(
    lot: SimulatedLot, pdf: RenderedPdf
) -> None:
    lines = "\n".join(pdf.pages).splitlines()
    start = next(n for n, line in enumerate(lines) if line.strip() == "Units that did not pass")
    end = next(n for n, line in enumerate(lines) if line.strip() == "Parameters")
    for index, overrides in OVERRIDES.items():
        serial = lot.units[index].serial
        shown = [line for line in lines[start:end] if line.strip().startswith(f"{serial} ")]
        assert len(shown) == 1 and re.search(r"\bfailed\b", shown[0]), shown
        for name, value in overrides.items():
            assert f"{name} = {value:g} {unit_of(name)}" in shown[0], shown[0]
    # The Pareto table: units failing each parameter, with the cumulative share.
    expected = Counter(name for overrides in OVERRIDES.values() for name in overrides)
    for name, units in expected.items():
        bars = [
            line
            for line in lines
            if re.fullmatch(rf"\s*{re.escape(name)}\b.*\s{units}\s+[\d.]+ %\s*", line)
        ]
        assert len(bars) == 1, f"{name} should fail {units} units"


def test_the_pdf_pages_are_numbered_n_of_total(pdf: RenderedPdf) -> None:
    assert len(pdf.pages) == pdf.page_count > 1
    for number, text in enumerate(pdf.pages, start=1):
        assert re.findall(r"page (\d+) of (\d+)", text) == [(str(number), str(pdf.page_count))]


def test_the_pdf_draws_the_parameter_distributions(pdf: RenderedPdf, tmp_path: Path) -> None:
    plots = pdf.page_with(r"^\s*Parameter distributions\s*$")
    titles = re.findall(r"\b(?:accel|gyro)\.[bK]\.\w+ \([^)]+\), n = \d+", pdf.pages[plots - 1])
    assert titles, "the distributions page names no histogram"
    area = len(titles) * HISTOGRAM_PLOT_PT2 * (RESOLUTION_DPI / 72) ** 2
    assert bar_pixels(page_pixels(pdf, plots, tmp_path)) >= BAR_SHARE * area
    units = pdf.page_with(r"^\s*Units\s*$")
    assert units != plots
    assert bar_pixels(page_pixels(pdf, units, tmp_path)) == 0
    save_pages_as_png(pdf, {1: "lot-report-page-1", plots: "lot-report-distributions"})


def save_pages_as_png(pdf: RenderedPdf, pages: dict[int, str]) -> None:
    """Pages as tests/artifacts/NAME.png, and docs/NAME.png (the README's) when
    TURNCAL_SCREENSHOTS=docs."""
    folders = [ARTIFACTS] + ([DOCS] if os.environ.get("TURNCAL_SCREENSHOTS") == "docs" else [])
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)
        for page, name in pages.items():
            only = ["-f", str(page), "-l", str(page), "-singlefile", "-png", "-r", "75"]
            subprocess.run([tool("pdftoppm"), *only, str(pdf.path), str(folder / name)], check=True)


# -- HTML --------------------------------------------------------------------------------------


@dataclass
class HtmlTable:
    title: str
    rows: list[list[str]] = dataclasses.field(default_factory=list)


class ReportPage(HTMLParser):
    """The page's images, every src/href, its tables (titled by the heading before them), <h1>."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[tuple[str, str]] = []
        self.references: list[tuple[str, str, str]] = []
        self.tables: list[HtmlTable] = []
        self.heading = ""
        self.styles = ""
        self._text: list[str] | None = None
        self._title = ""

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = {name: value or "" for name, value in attrs}
        for name in ("src", "href"):
            if name in values:
                self.references.append((tag, name, values[name]))
        if tag == "img":
            self.images.append((values.get("src", ""), values.get("alt", "")))
        elif tag in ("h1", "h2", "h3", "style"):
            self._text = []
        elif tag == "table":
            self.tables.append(HtmlTable(self._title))
        elif tag == "tr":
            self.tables[-1].rows.append([])
        elif tag in ("td", "th"):
            self._text = []

    def handle_endtag(self, tag: str) -> None:
        text = "".join(self._text or [])
        if tag in ("td", "th"):
            self.tables[-1].rows[-1].append(text)
        elif tag == "h1":
            self.heading = text
        elif tag in ("h2", "h3"):
            self._title = text
        elif tag == "style":
            self.styles += text
        if tag in ("td", "th", "h1", "h2", "h3", "style"):
            self._text = None

    def handle_data(self, data: str) -> None:
        if self._text is not None:
            self._text.append(data)

    def table(self, title: str) -> HtmlTable:
        found = [table for table in self.tables if table.title == title]
        assert len(found) == 1, f"{len(found)} tables titled {title!r}"
        return found[0]


def read_html(document: bytes) -> ReportPage:
    page = ReportPage()
    page.feed(document.decode("utf-8"))
    page.close()
    return page


@pytest.fixture(scope="module")
def html(lot: SimulatedLot) -> ReportPage:
    return read_html(lot_report(lot.store, LOT, "html"))


SVG_PREFIX = "data:image/svg+xml;base64,"


def svg_of(src: str) -> ET.Element:
    assert src.startswith(SVG_PREFIX), src[:60]
    return ET.fromstring(b64decode(src.removeprefix(SVG_PREFIX), validate=True))


def local_name(tag: str) -> str:
    return tag.rpartition("}")[2]


def test_the_html_is_self_contained(html: ReportPage) -> None:
    assert html.images
    for tag, attribute, value in html.references:
        assert value.startswith(SVG_PREFIX), f"<{tag} {attribute}={value[:60]!r}>"
    assert re.findall(r"url\(", html.styles) == []
    for src, alt in html.images:
        for element in svg_of(src).iter():
            for attribute, value in element.attrib.items():
                if local_name(attribute) in ("href", "src"):
                    assert value.startswith("#"), f"{alt}: {attribute}={value[:60]!r}"
            style = element.attrib.get("style", "")
            assert all(target.startswith("#") for target in re.findall(r"url\(([^)]*)\)", style)), (
                f"{alt}: {style}"
            )


def test_the_html_has_a_histogram_per_parameter_and_the_quality_plots(
    lot: SimulatedLot, html: ReportPage
) -> None:
    plots = {alt: svg_of(src) for src, alt in html.images}
    assert len(plots) == len(html.images), "two plots share a caption"
    for name in NAMES:
        bars = [e for e in plots[f"histogram of {name}"].iter() if local_name(e.tag) == "rect"]
        assert bars, f"the histogram of {name} has no bar"
    quality = [alt for alt in plots if alt.endswith("per unit")]
    shown = sorted(
        (triad, quantity)
        for alt in quality
        for triad in ("accel", "gyro")
        for quantity in ("residual RMS", "condition number")
        if alt.startswith(f"{triad} {quantity}")
    )
    assert len(shown) == len(quality) == 4
    assert sorted(set(shown)) == shown
    for alt in quality:
        dots = [e for e in plots[alt].iter() if local_name(e.tag) == "circle"]
        assert len(dots) == len(lot.calibrated()), f"{alt}: one dot per calibrated unit"


# -- CSV ---------------------------------------------------------------------------------------


def read_csv(document: bytes) -> tuple[list[str], list[dict[str, str]]]:
    reader = csv.DictReader(io.StringIO(document.decode("utf-8")))
    rows = list(reader)
    return list(reader.fieldnames or []), rows


@pytest.fixture(scope="module")
def csv_report(lot: SimulatedLot) -> tuple[list[str], list[dict[str, str]]]:
    return read_csv(lot_report(lot.store, LOT, "csv"))


def value_column(name: str) -> str:
    return f"{name} [{unit_of(name)}]"


def sigma_column(name: str) -> str:
    return f"{name} sigma [{unit_of(name)}]"


def test_the_csv_has_one_row_per_unit_and_a_column_per_parameter_and_sigma(
    lot: SimulatedLot, csv_report: tuple[list[str], list[dict[str, str]]]
) -> None:
    columns, rows = csv_report
    assert len(rows) == len(lot.units) == COUNT
    assert sorted(row["serial"] for row in rows) == sorted(unit.serial for unit in lot.units)
    assert {row["lot"] for row in rows} == {LOT}
    for name in NAMES:
        assert value_column(name) in columns and sigma_column(name) in columns


def test_the_csv_values_are_the_stored_estimates_in_report_units(
    lot: SimulatedLot, csv_report: tuple[list[str], list[dict[str, str]]]
) -> None:
    rows = {row["serial"]: row for row in csv_report[1]}
    for unit in lot.calibrated():
        assert unit.record is not None
        row = rows[unit.serial]
        assert (row["version_role"], int(row["version"])) == ("reported", unit.record.version)
        for name in NAMES:
            stored = unit.record.params[name]
            expected = in_report_units(name, stored.estimate)
            assert math.isclose(float(row[value_column(name)]), expected, rel_tol=1e-9), name
            sigma = in_report_units(name, stored.sigma, sigma=True)
            assert math.isclose(float(row[sigma_column(name)]), sigma, rel_tol=1e-9), name


def test_uncalibrated_units_have_empty_parameter_cells(
    lot: SimulatedLot, csv_report: tuple[list[str], list[dict[str, str]]]
) -> None:
    rows = {row["serial"]: row for row in csv_report[1]}
    missing = [unit for unit in lot.units if unit.record is None]
    assert len(missing) == UNCALIBRATED
    for unit in missing:
        row = rows[unit.serial]
        assert row["status"] == "not calibrated"
        assert all(row[value_column(n)] == row[sigma_column(n)] == "" for n in NAMES)
    statuses = Counter(row["status"] for row in csv_report[1])
    assert statuses["failed"] == len(OVERRIDES)


def test_the_html_parameter_table_carries_the_numbers_of_the_csv(
    html: ReportPage, csv_report: tuple[list[str], list[dict[str, str]]]
) -> None:
    heading, *rows = html.table("Parameters").rows
    assert heading[:7] == ["Parameter", "Unit", "n", "Mean", "Std", "Min", "Max"]
    shown = {row[0]: row for row in rows}
    assert sorted(shown) == sorted(NAMES)
    for name in NAMES:
        values = [float(r[value_column(name)]) for r in csv_report[1] if r[value_column(name)]]
        cells = dict(zip(heading, shown[name], strict=True))
        assert cells["Unit"] == unit_of(name)
        assert int(cells["n"]) == len(values)
        for column, expected in (
            ("Mean", statistics.fmean(values)),
            ("Std", statistics.stdev(values)),
            ("Min", min(values)),
            ("Max", max(values)),
        ):
            assert_printed(cells[column], expected, f"{column} of {name}")


def recalibrate(store: Store, lot: str, unit: SimulatedUnit) -> None:
    """A second version of the unit in a new run of ``lot``, one sigma off the first."""
    assert unit.record is not None
    old = unit.record
    run_id = store.create_run("SIM-A", [], "", {}, [SlotRequest(1, unit.serial, lot, PART)])
    params = {
        name: ParameterEstimate(value.estimate + value.sigma, value.sigma)
        for name, value in old.params.items()
    }
    store.add_calibration(dataclasses.replace(old, run_id=run_id, params=params))


def test_include_superseded_adds_one_row_for_a_recalibrated_unit(tmp_path: Path) -> None:
    store = Store.open(tmp_path / "lot.sqlite")
    try:
        units = add_simulated_lot(store, "L-SUPERSEDED", count=6, seed=SEED)
        recalibrated = units[2]
        assert recalibrated.record is not None
        recalibrate(store, "L-SUPERSEDED", recalibrated)
        _, reported = read_csv(lot_report(store, "L-SUPERSEDED", "csv"))
        _, everything = read_csv(lot_report(store, "L-SUPERSEDED", "csv", include_superseded=True))
    finally:
        store.close()
    assert len(reported) == len(units)
    assert {row["version_role"] for row in reported} == {"reported"}
    extra = [row for row in everything if row["version_role"] == "superseded"]
    assert len(everything) == len(units) + 1 and len(extra) == 1
    assert (extra[0]["serial"], int(extra[0]["version"])) == (recalibrated.serial, 1)
    newest = next(row for row in reported if row["serial"] == recalibrated.serial)
    assert int(newest["version"]) == 2
    for name in NAMES:
        old = recalibrated.record.params[name]
        stored = in_report_units(name, old.estimate)
        assert math.isclose(float(extra[0][value_column(name)]), stored, rel_tol=1e-9)
        moved = in_report_units(name, old.estimate + old.sigma)
        assert math.isclose(float(newest[value_column(name)]), moved, rel_tol=1e-9)


# -- lot names ---------------------------------------------------------------------------------

# The POSIX portable file name characters.
PORTABLE = re.compile(r"[A-Za-z0-9._-]+")


@pytest.mark.parametrize("name", ["L/7 a", "../up", 'R&D "7"', "a\\b:c*?<>|", "Lö\t\n"])
def test_unsafe_lot_names_give_a_safe_file_name(name: str) -> None:
    for report_format in FORMATS:
        filename = report_filename(name, report_format)
        assert PORTABLE.fullmatch(filename), filename
        assert Path(filename).name == filename and not Path(filename).is_absolute()
        assert filename.startswith("report-") and filename.endswith(f".{report_format}")


def test_a_safe_lot_name_is_kept_in_the_file_name() -> None:
    assert report_filename("L-7.a_b", "pdf") == "report-L-7.a_b.pdf"


@pytest.mark.parametrize("name", ["L/7 a", "R&D <7>", "A<B"])
def test_every_format_shows_the_lot_name_verbatim(name: str, tmp_path: Path) -> None:
    store = Store.open(tmp_path / "lot.sqlite")
    try:
        add_simulated_lot(store, name, count=4, seed=SEED)
        documents = {fmt: lot_report(store, name, fmt) for fmt in FORMATS}
    finally:
        store.close()
    assert read_html(documents["html"]).heading == f"Lot {name}: calibration report"
    assert {row["lot"] for row in read_csv(documents["csv"])[1]} == {name}
    path = tmp_path / "report.pdf"
    path.write_bytes(documents["pdf"])
    text = subprocess.run(
        [tool("pdftotext"), "-layout", str(path), "-"], capture_output=True, text=True, check=True
    ).stdout
    assert text.splitlines()[0].strip() == f"Lot {name}: calibration report"


def test_a_unit_failing_every_check_still_gives_a_pdf(tmp_path: Path) -> None:
    """24 parameters out of limits (and more reasons than the Pareto chart draws): the PDF
    renders, and its failure table lists every reason."""
    with Store.open(tmp_path / "lot.sqlite") as store:
        far = {name: 1e6 for name in NAMES}
        add_simulated_lot(store, "L-ALLFAIL", 3, seed=31, out_of_limits={0: far})
        document = lot_report(store, "L-ALLFAIL", "pdf")
    path = tmp_path / "report.pdf"
    path.write_bytes(document)
    text = subprocess.run(
        [tool("pdftotext"), "-layout", str(path), "-"], capture_output=True, text=True, check=True
    ).stdout
    for name in NAMES:
        assert f"{name} outside limits" in text, name


def test_csv_text_cells_cannot_become_formulas(tmp_path: Path) -> None:
    with Store.open(tmp_path / "lot.sqlite") as store:
        add_simulated_lot(store, "=HYPERLINK(1)", 2, seed=32, approver="+qe")
        rows = list(csv.DictReader(io.StringIO(lot_report(store, "=HYPERLINK(1)", "csv").decode())))
    assert {row["lot"] for row in rows} == {"'=HYPERLINK(1)"}
    assert all(row["serial"].startswith("'=") for row in rows)
    assert {row["reviewed_by"] for row in rows} == {"'+qe"}
    numbers = [row[value_column(name)] for row in rows for name in NAMES]
    assert any(cell.startswith("-") for cell in numbers)  # negative numbers are not escaped
    assert all(math.isfinite(float(cell)) for cell in numbers)
