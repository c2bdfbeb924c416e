"""Build the simulated bench of a station: the embedded default when no hardware is named."""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from turncal.drivers.sim import AxisLimits, ImuTruth, SimBench, SimGeometry, Site
from turncal.drivers.sim.noise import NOISE_PRESETS
from turncal.drivers.sim.thermal import ThermalConstants
from turncal.drivers.sim.thermal_truth import ThermalTruth
from turncal.drivers.sim.truth import UnitTruth
from turncal.service.calibration.calibrate import TRIADS, triad_rows
from turncal.service.calibration.kinematics import mounting_matrix
from turncal.service.plans.station_file import StationConfig, g_local
from turncal.service.store import Store


def unit_seed(station_seed: int, serial: str) -> int:
    """The truth of a simulated unit follows from the station seed and its serial."""
    return station_seed * 1_000_003 + zlib.crc32(serial.encode())


def build_bench(station: StationConfig, serials: Mapping[int, str]) -> SimBench:
    """A simulated table carrying a simulated IMU with the given serial in each slot."""
    site = station.site
    gravity = g_local(site)
    table = station.turntable
    limits = [
        AxisLimits(a.rate_max_deg_s, a.accel_max_deg_s2, a.position_min_deg, a.position_max_deg)
        for a in table.limits.axes()
    ]
    chamber = station.sim.chamber
    truths = {}
    for slot, serial in serials.items():
        config = station.slot_by_id(slot)
        seed = unit_seed(station.sim.seed, serial)
        truth = ImuTruth.random(seed, serial)
        if station.sim.thermal == "polynomial":
            thermal = ThermalTruth.random(
                np.random.default_rng((seed, 1)), hysteresis_c=station.sim.thermal_hysteresis_c
            )
            truth = dataclasses.replace(truth, thermal=thermal)
        truths[slot] = dataclasses.replace(
            truth,
            mounting=mounting_matrix(config.mounting_deg),
            lever_arm_m=np.asarray(config.lever_arm_m, dtype=float),
            **NOISE_PRESETS[station.sim.noise],
        )
    return SimBench(
        Site(site.latitude_deg, gravity),
        SimGeometry(
            table.geometry,
            (table.signs[0], table.signs[1], table.signs[2]),
            (table.zero_offset_deg[0], table.zero_offset_deg[1], table.zero_offset_deg[2]),
        ),
        limits,
        truths,
        speed=station.sim.speed,
        rate_hz={slot: station.slot_by_id(slot).rate_hz for slot in serials},
        seed=station.sim.seed,
        chamber=None if chamber is None else ThermalConstants(**chamber.model_dump()),
    )


def window_times(store: Store, run_id: int, slot: int) -> dict[str, list[float]]:
    """Per triad, the mean sample times of the windows its calibration used."""
    windows = store.windows(run_id, slot=slot)
    times: dict[str, list[float]] = {}
    for triad in TRIADS:
        chosen = [w.sample_time_s for w in triad_rows(windows, triad).windows]
        times[triad] = [t for t in chosen if t is not None]
    return times


def bench_truths(bench: SimBench, store: Store, run_id: int) -> dict[int, dict[str, float]]:
    """The 24 true parameters of every unit of a run, biases as seen by its windows."""
    return {slot: bench.run_truth(slot, window_times(store, run_id, slot)) for slot in bench.slots}


def file_truths(
    record: Mapping[str, Any], store: Store, run_id: int
) -> dict[int, dict[str, float]]:
    """The same from a truth file written by ``turncal sim --truth`` (slots as strings)."""
    return {
        int(slot): UnitTruth.from_json(entry).at_windows(window_times(store, run_id, int(slot)))
        for slot, entry in record.items()
    }
