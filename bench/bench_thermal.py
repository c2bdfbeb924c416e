"""Station time of a thermal calibration against the soak the thermal dynamics impose.

Runs ``turncal demo --thermal``'s chain (two simulated units, five set points,
accel-24 + gyro-quick at each) and prints, per set point, the soak the run
waited (IMU-clock seconds, that is simulated seconds), the floor the chamber's
lags set for the same criterion, and the run's own span. The floor: the unit
follows the air (time constant ``unit_tau_s``), which follows the set point
(``air_tau_s``); after a step of ``dT`` the unit's rate is
``dT (exp(-t / tau_u) - exp(-t / tau_a)) / (tau_u - tau_a)``, which falls below
``max_rate_c_per_min`` at ``t_rate``; the line through the last ``hold_s``
reads the rate about ``hold_s / 2`` earlier, so the floor is ``t_rate + hold_s / 2``.
Every slot of the table soaks in the same wait: a chamber run covers all of them.
"""

from __future__ import annotations

import asyncio
import math
import tempfile
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

from turncal.drivers.sim.thermal import ThermalConstants
from turncal.service.sim.thermal_demo import SOAK, THERMAL_SET_POINTS, run_thermal_demo
from turncal.service.store import Store

AIR_TAU_S, UNIT_TAU_S = 60.0, 180.0  # the thermal demo's [sim.chamber]
SPEED = 100.0


def soak_floor_s(step_c: float) -> float:
    """Seconds from a set-point step of ``step_c`` (degC) until the soak criterion holds."""
    limit = SOAK.max_rate_c_per_min / 60.0

    def rate(t: float) -> float:
        shape = math.exp(-t / UNIT_TAU_S) - math.exp(-t / AIR_TAU_S)
        return abs(step_c) * shape / (UNIT_TAU_S - AIR_TAU_S) - limit

    peak = math.log(UNIT_TAU_S / AIR_TAU_S) * UNIT_TAU_S * AIR_TAU_S / (UNIT_TAU_S - AIR_TAU_S)
    return float(brentq(rate, peak, 100 * UNIT_TAU_S)) + SOAK.hold_s / 2


def main() -> None:
    with tempfile.TemporaryDirectory() as folder:
        store = Store.open(Path(folder) / "bench.sqlite")
        demo = asyncio.run(run_thermal_demo(store, None, SPEED))
        previous = ThermalConstants().ambient_c
        total_soak = total_run = 0.0
        print("set point degC | soak waited s | floor s | run span s (simulated)")
        for run, set_point in zip(demo.runs, THERMAL_SET_POINTS, strict=True):
            soak = next(e["data"] for e in store.events(run.run_id) if e["kind"] == "soak")
            times = [w.sample_time_s or 0.0 for w in store.windows(run.run_id, slot=1)]
            span = float(np.ptp(times))
            floor = soak_floor_s(set_point - previous)
            print(f"{set_point:14.0f} | {soak['waited_s']:13.0f} | {floor:7.0f} | {span:10.0f}")
            total_soak += soak["waited_s"]
            total_run += span
            previous = set_point
        store.close()
    slots = len(demo.models)
    print(
        f"total: soak {total_soak / 3600:.2f} h, runs {total_run / 3600:.2f} h of simulated time "
        f"for {slots} slots ({(total_soak + total_run) / 3600 / slots:.2f} h per unit); "
        f"every slot of the table soaks in the same wait"
    )


if __name__ == "__main__":
    main()
