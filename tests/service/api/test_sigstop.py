"""The service process stopped (SIGSTOP) for 2 s in the middle of a run, then continued.

While it is stopped the simulator goes on: the table keeps its motion, the IMU
streams pile up or are dropped, every wait of the service expires at once when
it continues. The run rides through (a window taken again where its samples
stop or a link answered late) and completes within 4 sigma.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.support.processes import bearer, demo_bench, ended, serve, start_body, wait_for
from turncal.service.sim.demo import SimulatorProcess
from turncal.service.station.simulated_bench import file_truths
from turncal.service.store import Store

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
SPEED = 50.0
SERIALS = {1: "0000D001", 2: "0000D002"}
STOP_AT = 6  # windows per slot committed when the service is stopped


def test_a_service_stopped_for_two_seconds_completes_its_run(tmp_path: Path) -> None:
    station, db, keys = demo_bench(tmp_path, SERIALS, SPEED)
    simulator = SimulatorProcess(station, tmp_path / "truth.json")
    try:
        body = start_body(SERIALS, "STOP-1")
        with (
            serve(station, db, simulator.where) as (process, ready),
            httpx.Client(base_url=ready["url"], headers=bearer(keys["station"])) as line,
        ):
            run_id = line.post("/api/v1/runs", json=body).raise_for_status().json()["id"]
            wait_for(line, run_id, lambda v: min(s["windows"] for s in v["slots"]) >= STOP_AT)
            os.kill(process.pid, signal.SIGSTOP)
            time.sleep(2.0)
            os.kill(process.pid, signal.SIGCONT)
            final = wait_for(line, run_id, ended)
        assert final["status"] == "completed", final
    finally:
        truth = simulator.stop()
    with Store.open(db) as store:
        truths = file_truths(truth, store, run_id)
        for slot, serial in SERIALS.items():
            record = store.calibration(serial)
            errors = [
                (value.estimate - truths[slot][name]) / value.sigma
                for name, value in record.params.items()
            ]
            print(f"slot {slot}: worst |error|/sigma {np.max(np.abs(errors)):.2f}")
            assert np.max(np.abs(errors)) < 4.0, (slot, np.round(errors, 1))
