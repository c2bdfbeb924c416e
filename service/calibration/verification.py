"""Is a unit's written calibration in effect? A solve of the corrected unit against I and 0.

A unit that corrects its output with the compensation ``K_w^-1 (raw - b_w)`` of a
written version w, and is calibrated again, should show K = I and b = 0. What it
shows instead is ``K_w^-1 K`` and ``K_w^-1 (b - b_w)``: to first order the written
version's errors, so each parameter is judged against the written version's sigma
and the check's own, combined:

    normalised = (estimate - expected) / sqrt(sigma_check^2 + sigma_written^2)

The check passes when every normalised error is within ``bound`` (4 by default: with
24 parameters, an honest unit fails about once in 700 checks). A unit whose bias
moves from one power-up to the next by more than its sigma (bias repeatability)
fails the bias check; that is reported, not hidden.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from turncal.service.calibration.records import CalibrationRecord

VERIFY_BOUND = 4.0
"""Largest normalised error of any parameter of a verified unit."""


@dataclass(frozen=True)
class ParameterCheck:
    """One parameter of the check: estimate, the value expected (1 or 0) and the combined
    1-sigma, SI; ``normalised`` their difference in sigmas."""

    estimate: float
    expected: float
    sigma: float

    @property
    def normalised(self) -> float:
        return (self.estimate - self.expected) / self.sigma


@dataclass(frozen=True)
class Verification:
    """The check of unit ``serial`` against the version ``version`` written into it."""

    serial: str
    version: int
    run_id: int
    bound: float
    parameters: dict[str, ParameterCheck]

    @property
    def worst(self) -> str:
        """The parameter farthest from its expected value, in sigmas."""
        return max(self.parameters, key=lambda name: abs(self.parameters[name].normalised))

    @property
    def passed(self) -> bool:
        return abs(self.parameters[self.worst].normalised) <= self.bound

    def summary(self) -> str:
        """One line: passed or not, and the worst parameter."""
        worst = self.parameters[self.worst]
        verdict = "in effect" if self.passed else "NOT in effect"
        return (
            f"unit {self.serial}: calibration v{self.version} {verdict}; worst {self.worst} "
            f"{worst.normalised:+.2f} sigma (bound {self.bound:g})"
        )

    def as_json(self) -> dict[str, Any]:
        """The check as stored in the run's journal and answered by the API."""
        return {
            "serial": self.serial,
            "version": self.version,
            "run_id": self.run_id,
            "passed": self.passed,
            "bound": self.bound,
            "worst": self.worst,
            "parameters": {
                name: {
                    "estimate": check.estimate,
                    "expected": check.expected,
                    "sigma": check.sigma,
                    "normalised": check.normalised,
                }
                for name, check in self.parameters.items()
            },
        }


def verify_written(
    check: CalibrationRecord, written: CalibrationRecord, bound: float = VERIFY_BOUND
) -> Verification:
    """Judge the solve ``check`` of a corrected unit against the version ``written`` into it:
    every K and b parameter against 1 (K's diagonal) or 0."""
    parameters = {}
    for name, estimate in check.params.items():
        _, kind, element = name.split(".")
        if kind not in ("K", "b"):
            continue
        expected = 1.0 if kind == "K" and element[0] == element[1] else 0.0
        sigma = math.hypot(estimate.sigma, written.params[name].sigma)
        parameters[name] = ParameterCheck(estimate.estimate, expected, sigma)
    return Verification(check.serial, written.version, check.run_id, bound, parameters)
