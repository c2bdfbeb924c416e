"""Soak of the station service: runs back to back on one ``turncal serve`` (prints figures).

``turncal sim`` and ``turncal serve`` run as processes of their own, as on a
station PC. The service gets ``--runs`` calibrations of accel-24 + gyro-quick
on two simulated units, one after the other, through its REST API. After each
run, once the service has released the table, its resident memory (the median
of five reads over a second), open file descriptors and threads are read from
/proc; at the end each run's calibrations are compared with the
simulator's truth. Prints one line per run and the growth after the first run.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from turncal.service.sim.demo import SimulatorProcess, demo_station
from turncal.service.station.simulated_bench import file_truths
from turncal.service.store import Store
from turncal.service.store.keys import issue_key
from turncal.service.store.runs import SlotRequest

SERIALS = {1: "0000E001", 2: "0000E002"}


def process_figures(pid: int) -> tuple[float, int, int]:
    """Resident memory (MB), open file descriptors and threads of process ``pid``."""
    status = dict(
        line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
    )
    resident_mb = int(status["VmRSS"].split()[0]) / 1024
    return resident_mb, len(os.listdir(f"/proc/{pid}/fd")), int(status["Threads"])


def settled_figures(pid: int, reads: int = 5, apart_s: float = 0.2) -> tuple[float, int, int]:
    """``process_figures`` with the median resident memory of a few reads ``apart_s`` apart:
    one read can catch a passing peak (a response being built, a thread's buffers)."""
    taken = []
    for _ in range(reads):
        taken.append(process_figures(pid))
        time.sleep(apart_s)
    return float(np.median([t[0] for t in taken])), taken[-1][1], taken[-1][2]


def serve(station: Path, db: Path, where: dict[str, object]) -> tuple[subprocess.Popen[str], str]:
    command = [sys.executable, "-m", "turncal.service.cli", "serve", "--config", str(station)]
    command += ["--db", str(db), "--port", "0", "--turntable", str(where["turntable"])]
    imus = where["imu"]
    assert isinstance(imus, dict)
    for slot, target in imus.items():
        command += ["--imu", f"{slot}={target}"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    assert process.stdout is not None
    ready, _, _ = select.select([process.stdout], [], [], 60.0)
    if not ready:
        process.kill()
        raise SystemExit("turncal serve did not start within 60 s")
    return process, json.loads(process.stdout.readline())["url"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--speed", type=float, default=200.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="turncal-soak-") as folder:
        station = Path(folder) / "station.toml"
        requests = [SlotRequest(slot, serial) for slot, serial in SERIALS.items()]
        station.write_text(demo_station(args.speed, requests), encoding="utf-8")
        db = Path(folder) / "soak.sqlite"
        with Store.open(db) as store:
            key = issue_key(store, "station", "soak")[1]
        simulator = SimulatorProcess(station, Path(folder) / "truth.json")
        figures, run_ids = [], []
        try:
            process, url = serve(station, db, simulator.where)
            headers = {"Authorization": f"Bearer {key}"}
            body = {
                "slots": [{"slot": s, "serial": serial} for s, serial in SERIALS.items()],
                "lot": "SOAK",
                "part": "SIM-IMU",
                "profiles": ["accel-24", "gyro-quick"],
            }
            with httpx.Client(base_url=url, headers=headers, timeout=30.0) as client:
                for number in range(args.runs):
                    started = time.monotonic()
                    run_id = client.post("/api/v1/runs", json=body).raise_for_status().json()["id"]
                    while (view := client.get(f"/api/v1/runs/{run_id}").json())["status"] in (
                        "queued",
                        "running",
                    ):
                        time.sleep(0.2)
                    run_ids.append(run_id)
                    while client.get("/api/v1/health").json()["run_id"] is not None:
                        time.sleep(0.1)  # the run's wrap-up (its last events, the heap trim)
                    figures.append(settled_figures(process.pid))
                    memory, descriptors, threads = figures[-1]
                    print(
                        f"run {number + 1}: {view['status']} in {time.monotonic() - started:.1f} s;"
                        f" resident {memory:.1f} MB, {descriptors} open files, {threads} threads",
                        flush=True,
                    )
            process.terminate()
            process.wait(60)
        finally:
            truth = simulator.stop()
        with Store.open(db) as store:
            worst = 0.0
            for run_id in run_ids:
                truths = file_truths(truth, store, run_id)
                for slot, serial in SERIALS.items():
                    (record,) = [c for c in store.run_calibrations(run_id) if c.serial == serial]
                    worst = max(
                        worst,
                        *(
                            abs(value.estimate - truths[slot][name]) / value.sigma
                            for name, value in record.params.items()
                        ),
                    )
    first, last = figures[0], figures[-1]
    growth = 100.0 * (last[0] - first[0]) / first[0]
    print(
        f"after run 1 -> run {len(figures)}: resident {first[0]:.1f} -> {last[0]:.1f} MB "
        f"({growth:+.1f} %), open files {first[1]} -> {last[1]}, threads {first[2]} -> "
        f"{last[2]}; worst |error|/sigma over every run {worst:.2f}"
    )
    print(f"resident memory per run: {np.round([f[0] for f in figures], 1).tolist()}")


if __name__ == "__main__":
    main()
