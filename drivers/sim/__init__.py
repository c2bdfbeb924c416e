"""The simulated bench: table axes, IMU truth model and physics, in-process adapters."""

from turncal.drivers.sim.axis import AxisLimits, AxisMotion, SettleModel, SimAxis
from turncal.drivers.sim.bench import SimBench, SimClock, SimImuLink, SimTurntable, TableCommand
from turncal.drivers.sim.imu_model import (
    EARTH_RATE_RAD_S,
    ImuOutputs,
    ImuSimulator,
    ImuTruth,
    SimGeometry,
    Site,
    TrueInputs,
    parameter_truth,
    true_inputs,
)

__all__ = [
    "EARTH_RATE_RAD_S",
    "AxisLimits",
    "AxisMotion",
    "ImuOutputs",
    "ImuSimulator",
    "ImuTruth",
    "SettleModel",
    "SimAxis",
    "SimBench",
    "SimClock",
    "SimGeometry",
    "SimImuLink",
    "SimTurntable",
    "Site",
    "TableCommand",
    "TrueInputs",
    "parameter_truth",
    "true_inputs",
]
