"""The samples mode: station time to the paper's sigma, and solve time (prints figures).

1. For each shipped plan, from the plan check (white noise at the simulated
   bench's densities): its station time, the worst ratio of its K and bias
   sigmas to the paper plans' (window means) in each mode, and the station time
   it would need to reach the paper's K sigmas if its dwell were scaled
   (time x worst K ratio squared; "reaches" when the ratio is at most 1).
2. One run of the paper plans on the in-process bench (1 slot, 200x); its
   windows are then solved in each mode several times on one core (BLAS
   threads 1): median and worst per slot, and 16 slots in a row, which is what
   a 16-slot run's solve costs (slots are solved one after another); and its
   K diagonal sigmas in each mode beside the plan check's prediction.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import asyncio
import statistics
import tempfile
import time
from pathlib import Path

from turncal.service.calibration.calibrate import solve_windows
from turncal.service.calibration.records import SOLVER_MODES
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.design import check_plan
from turncal.service.plans.search_path import SearchPath
from turncal.service.plans.station_file import default_sim_station
from turncal.service.plans.targets import PAPER_PLANS, compare
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import RunContext, execute_run
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

PLANS = (
    ("paper-accel-72", "paper-gyro-21"),
    ("accel-24", "gyro-quick"),
    ("accel-24", "paper-gyro-21"),
    ("rapid",),
)


def station_times() -> None:
    search = SearchPath.of(environ={})
    station = default_sim_station()
    paper = check_plan([search.profile(name) for name in PAPER_PLANS], station)
    print("plan                              time    mode     K ratio  bias ratio  time to K")
    for names in PLANS:
        check = check_plan([search.profile(name) for name in names], station)
        for mode in SOLVER_MODES:
            verdict = compare(check, paper, mode)
            ratio = verdict.worst_matrix[1]
            needed = check.total_time_s * max(ratio, 1.0) ** 2
            print(
                f"{' + '.join(names):32s} {check.total_time_s:6.0f} s  {mode:8s} "
                f"{ratio:7.2f}  {verdict.worst_bias[1]:10.2f}  {needed:7.0f} s"
                + ("  (reaches)" if verdict.reached else "")
            )


def solve_times(repeats: int) -> None:
    search = SearchPath.of(environ={})
    station = default_sim_station(1)
    station = station.model_copy(update={"sim": station.sim.model_copy(update={"speed": 200.0})})
    plan = accept_plan([search.profile(name) for name in PAPER_PLANS], station)
    with tempfile.TemporaryDirectory() as folder:
        store = Store.open(Path(folder) / "bench.sqlite")
        drivers = build_drivers(station, {1: "BE000001"})
        context = RunContext(station, drivers, store)
        result = asyncio.run(execute_run(context, [SlotRequest(1, "BE000001", "L", "")], plan))
        windows = store.windows(result.run_id, slot=1)
        store.close()
    rate = sum(w.rate_moments is not None for w in windows)
    print(f"\nsolve of one slot's {len(windows)} windows ({rate} with samples), one core:")
    predicted = check_plan([search.profile(name) for name in PAPER_PLANS], station).triads
    for mode in SOLVER_MODES:
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            solutions = solve_windows(windows, True, None, mode)
            times.append(time.perf_counter() - started)
        median = statistics.median(times)
        print(
            f"  {mode:8s} median {median * 1e3:7.1f} ms, worst {max(times) * 1e3:7.1f} ms; "
            f"16 slots {16 * median:5.1f} s"
        )
        for triad, solution in solutions.items():
            design = predicted[triad]
            assert design is not None
            expected = design.samples_sigma if mode == "samples" else design.sigma
            measured = [solution.K_sigma[k, k] * 1e6 for k in range(3)]
            planned = [expected[f"{triad}.K.{axis}{axis}"] for axis in "xyz"]
            print(
                f"    {triad} K diagonal sigma {' / '.join(f'{m:.1f}' for m in measured)} ppm, "
                f"predicted {' / '.join(f'{p:.1f}' for p in planned)}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    arguments = parser.parse_args()
    station_times()
    solve_times(arguments.repeats)


if __name__ == "__main__":
    main()
