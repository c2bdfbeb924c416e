"""A line program: calibrate a tray of units, follow the run, fetch each verdict and export.

    TURNCAL_URL=http://127.0.0.1:8000 TURNCAL_KEY=tc_... \\
        python examples/line_program.py --lot LOT-7 --part SIM-IMU 1=0000A001 2=0000A002

The key is a station key (``turncal keys create --role station``). Each unit's
calibration is written to ``--out`` as ``SERIAL-vVERSION.json``, the bytes of
``turncal export``. Exit code: 0 when every unit passed its part's limits, 1
when one failed (or its slot failed, or the run did not complete), 2 when the
service refused the tray (a bad serial, a busy table, a plan the part refuses).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from turncal.client import TurncalClient, TurncalError

PROFILES = ["accel-24", "gyro-quick"]


def tray(entries: list[str]) -> dict[int, str]:
    """``SLOT=SERIAL`` entries as slot -> serial."""
    serials = {}
    for entry in entries:
        slot, _, serial = entry.partition("=")
        if not slot.isdigit() or not serial:
            raise SystemExit(f"a tray entry is SLOT=SERIAL, not {entry!r}")
        serials[int(slot)] = serial
    return serials


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("units", nargs="+", help="SLOT=SERIAL, one per unit on the tray")
    parser.add_argument("--lot", required=True)
    parser.add_argument("--part", required=True)
    parser.add_argument("--profile", action="append", help="default: accel-24, gyro-quick")
    parser.add_argument("--out", type=Path, default=Path("exports"))
    arguments = parser.parse_args()
    url = os.environ.get("TURNCAL_URL", "http://127.0.0.1:8000")
    key = os.environ["TURNCAL_KEY"]
    with TurncalClient(url, key) as line:
        try:
            run = line.start_run(
                tray(arguments.units), arguments.lot, arguments.part, arguments.profile or PROFILES
            )
        except TurncalError as refusal:
            print(f"refused: {refusal.detail}", file=sys.stderr)
            return 2
        print(f"run {run.id} started: {len(run.slots)} units, {run.steps} steps", flush=True)
        for event in line.events(run.id):
            if event.name == "state" and event.id is not None:  # a change, not a snapshot
                print(f"run {run.id}: {event.data['status']}", flush=True)
            elif event.name == "calibration":
                data = event.data
                verdict = {True: "passed", False: "failed", None: "no limits"}[data["passed"]]
                print(f"unit {data['serial']}: version {data['version']} {verdict}", flush=True)
        final = line.run(run.id)
        arguments.out.mkdir(parents=True, exist_ok=True)
        everything_passed = final.status == "completed"
        for slot in final.slots:
            if slot.calibration is None:
                print(f"slot {slot.slot} ({slot.serial}): no calibration, {slot.reason}")
                everything_passed = False
                continue
            version = slot.calibration.version
            exported = line.export(slot.serial, version, "json")
            target = arguments.out / f"{slot.serial}-v{version}.json"
            target.write_bytes(exported)
            passed = slot.calibration.passed is True
            everything_passed &= passed
            print(f"slot {slot.slot} ({slot.serial}): {'PASS' if passed else 'FAIL'} -> {target}")
    return 0 if everything_passed else 1


if __name__ == "__main__":
    sys.exit(main())
