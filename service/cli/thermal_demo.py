"""``turncal demo --thermal``: what it prints (one table per unit) and its exit code."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from turncal.service.calibration.units import report_scale
from turncal.service.cli.common import opened_store
from turncal.service.cli.output import progress_bar, progress_printer, write_json
from turncal.service.sim.thermal_demo import run_thermal_demo, thermal_demo_json, worst_errors


def thermal_demo(out: Console, speed: float, json_out: Path | None, db: str | None) -> None:
    """Run the thermal demo, print each unit's model against the truth, write ``--json``."""
    with opened_store(db) as (store, raw_dir), progress_bar() as progress:
        demo = asyncio.run(
            run_thermal_demo(store, raw_dir, speed, on_progress=progress_printer(progress))
        )
    document = thermal_demo_json(demo)
    for unit in document["units"]:
        out.print(_unit_table(unit))
    coefficients, held_out = worst_errors(document)
    wall = sum(run["wall_s"] for run in document["runs"])
    out.print(
        f"{len(document['runs'])} runs in {wall:.0f} s: worst |error|/sigma of the thermal "
        f"coefficients {coefficients:.2f}, of the model between the set points {held_out:.2f}"
    )
    write_json(json_out, document)


def _unit_table(unit: dict[str, Any]) -> Table:
    temperatures = ", ".join(f"{t:.1f}" for t in unit["temperatures_c"])
    table = Table("parameter", "order", "c1 (per degC)", "true", "error", "between set points")
    table.title = f"slot {unit['slot']}, unit {unit['serial']}: calibrated at {temperatures} degC"
    for name, fitted in unit["thermal"].items():
        factor, report_unit = report_scale(name)
        slope = fitted.get("c1")
        between = ", ".join(
            f"{temperature}: {entry['error']:+.2f}"
            for temperature, entry in fitted["held_out"].items()
        )
        table.add_row(
            name,
            str(fitted["order"]),
            "-" if slope is None else f"{slope['estimate'] * factor:.4g} {report_unit}",
            "-" if slope is None else f"{slope['true'] * factor:.4g}",
            "-" if slope is None else f"{slope['error']:+.2f}",
            between,
        )
    return table
