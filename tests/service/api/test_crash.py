"""The service killed with SIGKILL in the middle of a run, restarted, and the run resumed.

``turncal sim`` and ``turncal serve`` are separate processes, as on a station
PC; the service is killed without any chance to clean up. After the restart
the run is found interrupted, resumes after its last committed window (the
table re-positioned first) and completes; no committed window is lost or
changed, and the calibration is within 4 sigma of the simulator's truth.
"""

from __future__ import annotations

import signal
from pathlib import Path

import httpx
import pytest

from tests.support.processes import bearer, demo_bench, ended, serve, start_body, wait_for
from turncal.service.sim.demo import SimulatorProcess
from turncal.service.station.simulated_bench import file_truths
from turncal.service.store import Store

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser
SPEED = 50.0
SERIALS = {1: "0000C001", 2: "0000C002"}
KILL_AFTER_WINDOWS = 8  # per slot: well into the accelerometer profile


def test_a_killed_service_resumes_its_run_to_an_honest_calibration(tmp_path: Path) -> None:
    station, db, keys = demo_bench(tmp_path, SERIALS, SPEED)
    simulator = SimulatorProcess(station, tmp_path / "truth.json")
    try:
        body = start_body(SERIALS, "CRASH-1")
        with serve(station, db, simulator.where) as (process, ready):
            with httpx.Client(base_url=ready["url"], headers=bearer(keys["station"])) as line:
                run_id = line.post("/api/v1/runs", json=body).raise_for_status().json()["id"]
                wait_for(
                    line,
                    run_id,
                    lambda v: min(s["windows"] for s in v["slots"]) >= KILL_AFTER_WINDOWS,
                )
            process.send_signal(signal.SIGKILL)
            process.wait(30)
        with Store.open(db) as store:
            before = store.windows(run_id)
            assert store.run(run_id).status == "running"
        with serve(station, db, simulator.where) as (process, ready):
            assert ready["interrupted"] == [run_id]
            with httpx.Client(base_url=ready["url"], headers=bearer(keys["technician"])) as tech:
                assert tech.get(f"/api/v1/runs/{run_id}").json()["status"] == "interrupted"
                tech.post(f"/api/v1/runs/{run_id}/resume").raise_for_status()
                final = wait_for(tech, run_id, ended)
        assert final["status"] == "completed", final
    finally:
        truth = simulator.stop()
    with Store.open(db) as store:
        after = store.windows(run_id)
        assert after[: len(before)] == before  # nothing lost, nothing rewritten
        for slot in SERIALS:
            sequences = [w.sequence for w in after if w.slot == slot]
            assert sequences == list(range(len(sequences))), sequences
        assert len(after) > len(before)
        truths = file_truths(truth, store, run_id)
        for slot, serial in SERIALS.items():
            record = store.calibration(serial)
            assert record.run_id == run_id
            errors = {
                name: (value.estimate - truths[slot][name]) / value.sigma
                for name, value in record.params.items()
            }
            worst = max(errors, key=lambda name: abs(errors[name]))
            print(f"slot {slot}: worst {worst} {errors[worst]:+.2f} sigma")
            assert abs(errors[worst]) < 4.0, (slot, worst, errors[worst])
