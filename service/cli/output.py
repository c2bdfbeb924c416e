"""What the commands print: progress on stderr, result tables, the ``--json`` document."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from turncal.service.calibration.records import CalibrationRecord
from turncal.service.calibration.units import drift_in_report_units, report_scale, report_value
from turncal.service.cli.common import FAILED, PASSED, UsageError, err_console
from turncal.service.plans.search_path import Folder, Found
from turncal.service.plans.targets import BIAS_FACTOR, TargetVerdict
from turncal.service.station import run_control
from turncal.service.station.runner import RunResult

Truths = dict[int, dict[str, float]]
G_STANDARD = 9.80665


def verdict(passed: bool | None) -> str:
    """``passed``, ``failed``, or ``none`` (judged against no part's limits)."""
    return {True: "passed", False: "failed", None: "none"}[passed]


def run_exit_code(result: RunResult) -> int:
    """1 when a slot failed or a unit failed its part's limits, else 0."""
    failed = any(record.passed is False for record in result.calibrations.values())
    return FAILED if failed or result.failed_slots else PASSED


def progress_bar() -> Progress:
    """A progress bar on stderr, so that stdout stays machine-readable."""
    columns = (TextColumn("{task.description:<40}"), BarColumn(), TimeElapsedColumn())
    return Progress(*columns, console=err_console)


def progress_printer(progress: Progress) -> Callable[[run_control.Progress], None]:
    """The sequencer's progress hook, drawn on ``progress``."""
    task = progress.add_task("starting", total=1.0)

    def update(event: run_control.Progress) -> None:
        done = (event.step - 1 + event.window_fraction) / event.steps
        label = f"{event.profile} step {event.step}/{event.steps} {event.phase}"
        progress.update(task, completed=done, description=label)

    return update


def _unit_table(slot: int, record: CalibrationRecord, truth: Mapping[str, float] | None) -> Table:
    """True value, estimate, 1-sigma and normalised error of each parameter (report units)."""
    table = Table(title=f"slot {slot}  serial {record.serial}  v{record.version}")
    for column in ("parameter", "unit", "true", "estimate", "1-sigma", "(est-true)/sigma"):
        table.add_column(column, justify="right")
    for name, value in record.params.items():
        factor, unit = report_scale(name)
        true = truth[name] if truth else None
        cells = [name, unit]
        cells.append("" if true is None else f"{report_value(name, true):.3f}")
        cells += [f"{report_value(name, value.estimate):.3f}", f"{value.sigma * factor:.3f}"]
        cells.append("" if true is None else f"{(value.estimate - true) / value.sigma:+.2f}")
        table.add_row(*cells)
    return table


def print_units(out: Console, result: RunResult, truths: Truths | None) -> None:
    """A table per calibrated unit with its fit and verdict, and a line per failed slot."""
    for slot, record in sorted(result.calibrations.items()):
        out.print(_unit_table(slot, record, truths.get(slot) if truths else None))
        if record.bias_drift:
            drifts = ", ".join(
                f"{name} {drift_in_report_units(name, value.estimate):+.3f}"
                f"±{drift_in_report_units(name, value.sigma):.3f}"
                for name, value in record.bias_drift.items()
            )
            out.print(f"bias drift (mg/h, deg/h per h): {drifts}")
        if record.lever_arm_error:
            levers = ", ".join(
                f"{name} {value.estimate * 1e3:+.3f}±{value.sigma * 1e3:.3f}"
                for name, value in record.lever_arm_error.items()
            )
            out.print(f"lever arm minus the station file's (mm): {levers}")
        rms, condition = record.residual_rms, record.condition
        out.print(
            f"residual RMS: accel {rms['accel'] * 1e3 / G_STANDARD:.4f} mg, "
            f"gyro {math.degrees(rms['gyro']) * 3600:.3f} deg/h; "
            f"condition: accel {condition['accel']:.2f}, gyro {condition['gyro']:.2f}"
        )
        if record.passed is not None:
            reasons = "".join(f"; {failure['message']}" for failure in record.failures)
            shown = f"{verdict(record.passed)} (part {record.part}){reasons}"
            out.print(f"slot {slot}: {escape(shown)}", highlight=False)
    for slot, reason in sorted(result.failed_slots.items()):
        out.print(f"slot {slot}: failed: {escape(reason)}", highlight=False)


def result_json(
    result: RunResult, serials: Mapping[int, str], truths: Truths | None = None
) -> dict[str, Any]:
    """The ``--json`` result of docs/design.md section 8; ``serials`` of every slot of the run."""
    units: list[dict[str, Any]] = []
    for slot, record in result.calibrations.items():
        params: dict[str, dict[str, float]] = {}
        for name, value in record.params.items():
            entry = {"estimate": value.estimate, "sigma": value.sigma}
            if truths is not None and slot in truths:
                entry["true"] = truths[slot][name]
            params[name] = entry
        units.append(
            {
                "slot": slot,
                "serial": record.serial,
                "lot": result.lots.get(slot, ""),
                "version": record.version,
                "params": params,
                "residual_rms": record.residual_rms,
                "condition": record.condition,
                "verdict": verdict(record.passed),
                "failures": record.failures,
            }
        )
    for slot, reason in result.failed_slots.items():
        units.append(
            {
                "slot": slot,
                "serial": serials.get(slot, ""),
                "lot": result.lots.get(slot, ""),
                "verdict": "failed",
                "failures": [{"check": "slot", "message": reason}],
            }
        )
    units.sort(key=lambda unit: int(unit["slot"]))
    return {"run_id": result.run_id, "units": units, "wall_s": result.wall_s}


def check_json_target(path: Path | None) -> None:
    """Refuse a ``--json`` file whose folder does not exist, before anything moves."""
    if path is not None and path != Path("-") and not path.parent.is_dir():
        raise UsageError(f"--json {path}: no folder {path.parent}")


def write_json(path: Path | None, payload: dict[str, Any]) -> None:
    """The result to ``path``, to stdout for ``-``, nowhere for None."""
    if path is None:
        return
    text = json.dumps(payload, indent=2)
    if path == Path("-"):
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
        return
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as error:
        raise UsageError(f"cannot write the result to {path}: {error.strerror or error}") from None


def sigma_table(
    triad: str, sigma: Mapping[str, float], samples_sigma: Mapping[str, float] | None = None
) -> Table:
    """Predicted 1-sigmas as a matrix: one row per output axis, bias then K columns; with
    ``samples_sigma`` different from ``sigma``, a row per axis for each solver mode."""
    bias_unit = report_scale(f"{triad}.b.x")[1]
    modes = [("windows", sigma)]
    if samples_sigma and samples_sigma != sigma:
        modes.append(("samples", samples_sigma))
    else:
        modes = [("both", sigma)]
    table = Table(
        f"{triad} axis", "mode", f"bias ({bias_unit})", *(f"K .{column}" for column in "xyz")
    )
    table.caption = "K: ppm on the diagonal, mrad off it"
    for row in "xyz":
        for mode, values in modes:
            cells = [
                values[f"{triad}.b.{row}"],
                *(values[f"{triad}.K.{row}{col}"] for col in "xyz"),
            ]
            table.add_row(row, mode, *(f"{value:.4g}" for value in cells))
    return table


def verdict_line(verdict: TargetVerdict) -> str:
    """One mode's comparison with a target, as ``turncal profile check --target`` prints it."""
    K_name, K_ratio = verdict.worst_matrix
    bias_name, bias_ratio = verdict.worst_bias
    said = "reaches it" if verdict.reached else "misses it"
    return (
        f"{verdict.mode} mode {said}: K sigma up to {K_ratio:.2f}x the target's ({K_name}), "
        f"bias up to {bias_ratio:.2f}x ({bias_name}; {BIAS_FACTOR}x allowed)"
    )


def listing_lines(found: Sequence[Found], folders: Sequence[Folder]) -> list[str]:
    """Name, origin and file of each name on a search path, then the files it shadows.

    Plain aligned columns, never wrapped, so that file paths stay whole.
    """
    origins = {folder.path: folder.origin for folder in folders}
    rows = [("name", "origin", "file"), *((f.name, f.origin, str(f.path)) for f in found)]
    name_width = max(len(row[0]) for row in rows)
    origin_width = max(len(row[1]) for row in rows)
    lines = []
    for index, (name, origin, path) in enumerate(rows):
        lines.append(f"{name:<{name_width}}  {origin:<{origin_width}}  {path}")
        shadowed = found[index - 1].shadows if index else ()
        indent = " " * (name_width + origin_width + 4)
        for hidden in shadowed:
            lines.append(f"{indent}shadows {hidden} ({origins[hidden.parent]})")
    return lines
