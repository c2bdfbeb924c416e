"""Report units for people: mg, ppm, deg/h (SI stays inside)."""

from __future__ import annotations

import math

G_STANDARD = 9.80665


def report_scale(name: str) -> tuple[float, str]:
    """(factor, unit) turning an SI parameter value into report units.

    Biases: accel m/s^2 -> mg, gyro rad/s -> deg/h. K entries: ppm of the
    deviation from the identity for the diagonal, ppm (= urad) off it.
    """
    triad, kind, _ = name.split(".")
    if kind == "b":
        return (1e3 / G_STANDARD, "mg") if triad == "accel" else (180 / math.pi * 3600, "deg/h")
    return 1e6, "ppm"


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
