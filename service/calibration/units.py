"""Report units for people: mg, deg/h, ppm, mrad (SI stays inside)."""

from __future__ import annotations

import math

G_STANDARD = 9.80665


def report_scale(name: str) -> tuple[float, str]:
    """(factor, unit) turning an SI parameter value into report units.

    Biases: accel m/s^2 -> mg, gyro rad/s -> deg/h. K entries: the diagonal
    (scale factor) in ppm of its deviation from 1, the off-diagonal
    (misalignment and cross-coupling) in mrad.
    """
    triad, kind, axes = name.split(".")
    if kind == "b":
        return (1e3 / G_STANDARD, "mg") if triad == "accel" else (180 / math.pi * 3600, "deg/h")
    return (1e6, "ppm") if axes[0] == axes[1] else (1e3, "mrad")


def drift_in_report_units(name: str, value_si_per_s: float) -> float:
    """A bias drift (SI per second) in mg per hour or deg/h per hour."""
    triad = name.split(".")[0]
    factor, _ = report_scale(f"{triad}.b.x")
    return value_si_per_s * 3600.0 * factor


def report_value(name: str, value_si: float) -> float:
    """A parameter estimate in report units; diagonal K entries relative to 1."""
    factor, _ = report_scale(name)
    if name.endswith(("K.xx", "K.yy", "K.zz")):
        value_si -= 1.0
    return value_si * factor
