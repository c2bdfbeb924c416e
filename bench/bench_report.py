"""Time of a lot report per format (prints figures; not a test).

Fills a temporary store with a simulated lot (default 1000 units, a few out of
limits and a few uncalibrated; service/simulated_lot.py), then builds the
report content and renders it as HTML, PDF and CSV several times, in this
process. Prints the median and the worst of each step and of the whole
request (read from the store + content + render), the document sizes, and the
wall time of ``turncal report`` in a new process (imports included).
The issue asks for a 1,000-unit lot in under 10 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

from turncal.service.reports.lot import build_lot_report
from turncal.service.reports.render import RENDERERS, lot_report
from turncal.service.sim.lot import add_simulated_lot
from turncal.service.store import Store

LOT = "BENCH-LOT"


def timed(action: Callable[[], object], repeats: int) -> tuple[list[float], object]:
    """Wall times (s) of ``repeats`` calls and the last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = action()
        times.append(time.perf_counter() - start)
    return times, result


def line(label: str, times: list[float], extra: str = "") -> None:
    print(
        f"{label:<26} median {statistics.median(times):6.2f} s   worst {max(times):6.2f} s  {extra}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--units", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        store = Store.open(Path(folder) / "bench.sqlite")
        start = time.perf_counter()
        failing = {
            7: {"accel.b.y": 75.0},
            31: {"gyro.K.xy": 15.0},
            90: {"residual_rms.gyro": 1500.0},
        }
        add_simulated_lot(store, LOT, args.units, seed=11, out_of_limits=failing, uncalibrated=3)
        print(
            f"lot of {args.units} units stored in {time.perf_counter() - start:.1f} s "
            f"({os.cpu_count()} CPUs)"
        )
        content_times, report = timed(lambda: build_lot_report(store, LOT), args.repeats)
        line("content (store + stats)", content_times)
        for name, render in RENDERERS.items():
            render_times, document = timed(partial(render, report), args.repeats)
            size = len(document) if isinstance(document, bytes) else 0
            line(f"render {name}", render_times, f"{size / 1e6:.2f} MB")
        for name in ("html", "pdf", "csv"):
            request_times, _ = timed(partial(lot_report, store, LOT, name), args.repeats)
            line(f"whole report {name}", request_times)
        store.close()
        for name in ("html", "pdf", "csv"):
            out = Path(folder) / f"report.{name}"
            command = [sys.executable, "-m", "turncal.service.cli", "report", "--lot", LOT]
            command += [
                "--format",
                name,
                "--out",
                str(out),
                "--db",
                str(Path(folder) / "bench.sqlite"),
            ]
            cli_times, _ = timed(
                partial(subprocess.run, command, check=True, capture_output=True), args.repeats
            )
            line(f"turncal report {name}", cli_times, "(a new process each time)")


if __name__ == "__main__":
    main()
