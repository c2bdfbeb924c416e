"""Any motion profile: random valid plans are calibrated honestly or refused before they move.

Each plan mixes static positions and rate steps with the fast axis outer, middle or inner,
rates of both signs and starts away from zero; every fourth is made degenerate (gravity
never leaves one plane, or every rate about one axis), and every fifth is run against a
part whose sigma limits its prediction cannot meet. Even plans run in the windows mode,
odd ones in the samples mode. A plan is either refused by ``accept_plan`` with its reason,
or run on the simulated bench and solved from the same windows in each mode that accepts
it, every parameter within 4 sigma of the truth.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.support.calibration import normalised_errors, resolved
from tests.support.stations import sim_station
from turncal.service.calibration.records import SOLVER_MODES
from turncal.service.plans.acceptance import PlanRefused, accept_plan, undetermined
from turncal.service.plans.parts import load_part_file
from turncal.service.plans.profiles import Profile, parse_profile
from turncal.service.station.connections import build_drivers
from turncal.service.station.runner import RunContext, execute_run
from turncal.service.station.simulated_bench import bench_truths
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system

PLANS = 24
TIGHT_PART = """\
part: TIGHT-GYRO
limits_version: 1
description: a gyro K no plan here can reach
params:
  accel.b: [-60, 60]
  gyro.b: [-4500, 4500]
  accel.K.diag: [-18000, 18000]
  accel.K.off: [-12, 12]
  gyro.K.diag: [-18000, 18000]
  gyro.K.off: [-12, 12]
sigma_max:
  gyro.K.diag: 0.5
"""


def _angles(rng: np.random.Generator, middle_span: int) -> list[float]:
    return [
        float(rng.choice(np.arange(0, 360, 15))),
        float(rng.choice(np.arange(-middle_span, middle_span + 1, 15))),
        float(rng.choice(np.arange(0, 360, 15))),
    ]


def random_plan(index: int) -> Profile:
    """A random plan; every fourth degenerate in one of two ways."""
    rng = np.random.default_rng(1000 + index)
    flat = index % 4 == 3
    steps: list[dict[str, Any]] = []
    for _ in range(rng.integers(6, 11)):
        angles = _angles(rng, 90)
        if flat and index % 8 == 3:
            angles[1:] = [0.0, 0.0]  # only the vertical outer axis moves: gravity stays put
        steps.append({"static": {"angles_deg": angles, "dwell_s": float(rng.choice([10, 20]))}})
    for _ in range(rng.integers(2, 6)):
        fast = 0 if flat else int(rng.integers(0, 3))
        rates = [0.0, 0.0, 0.0]
        rates[fast] = float(rng.choice([-1, 1]) * rng.choice(np.arange(40, 301, 20)))
        for axis in range(3):
            if axis != fast and not flat and rng.random() < 0.5:
                rates[axis] = float(rng.choice([-1, 1]) * rng.choice(np.arange(2, 21, 2)))
        start = [0.0, 0.0, 0.0] if flat else _angles(rng, 60)
        rate = {"rates_deg_s": rates, "start_deg": start, "dwell_s": float(rng.choice([10, 20]))}
        steps.append({"rate": {**rate, "spin_up_s": 2.0}})
    order = rng.permutation(len(steps))
    return parse_profile(
        {"name": f"random-{index}", "description": "random", "steps": [steps[i] for i in order]}
    )


@pytest.mark.parametrize("index", range(PLANS))
def test_a_random_plan_is_calibrated_honestly_or_refused(
    index: int, store: Store, tmp_path: Path
) -> None:
    profile = random_plan(index)
    mode = "samples" if index % 2 else "windows"
    station = sim_station(1, speed=100, seed=index + 1).with_solver_mode(mode)
    part = None
    if index % 5 == 4:
        (tmp_path / "TIGHT-GYRO.yaml").write_text(TIGHT_PART)
        part = load_part_file(tmp_path / "TIGHT-GYRO.yaml", "TIGHT-GYRO")
    try:
        plan = accept_plan([profile], station, part)
    except PlanRefused as refusal:
        reason = str(refusal)
        assert "rank" in reason or "predicted sigma" in reason, reason
        return
    assert index % 4 != 3 and part is None, "a degenerate plan or an unreachable part ran"
    serial = f"{0xD0000000 + index:08X}"
    drivers = build_drivers(station, {1: serial})
    context = RunContext(station, drivers, store)
    result = asyncio.run(execute_run(context, [SlotRequest(1, serial, "LOT-P", "")], plan))
    assert drivers.bench is not None
    truths = bench_truths(drivers.bench, store, result.run_id)
    for each in SOLVER_MODES:
        if each != mode and undetermined(plan.check, each):
            continue  # that mode would have refused the plan
        errors = normalised_errors(resolved(store, result, each), truths)
        assert len(errors) == 24 and np.max(np.abs(errors)) < 4.0, (each, np.round(errors, 1))
