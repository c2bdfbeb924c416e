"""Does a plan reach a target's precision? Predicted sigmas against another plan's.

The paper's target is its own two plans solved from window means (the
paper's method): a plan reaches it when every K sigma (accelerometer and gyro)
is at most the target's and every bias sigma at most ``BIAS_FACTOR`` times it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from turncal.service.calibration.records import SolverMode
from turncal.service.plans.design import PlanCheck

PAPER_PLANS: Final = ("paper-accel-72", "paper-gyro-21")
BIAS_FACTOR = 2.5
"""A bias sigma may be this many times the target's."""


@dataclass(frozen=True)
class TargetVerdict:
    """One mode's comparison: the worst ratio of a K (scale and misalignment matrix) sigma
    and of a bias sigma (plan over target, with the parameter's name)."""

    mode: SolverMode
    worst_matrix: tuple[str, float]
    worst_bias: tuple[str, float]

    @property
    def reached(self) -> bool:
        return self.worst_matrix[1] <= 1.0 and self.worst_bias[1] <= BIAS_FACTOR


def compare(check: PlanCheck, target: PlanCheck, mode: SolverMode) -> TargetVerdict:
    """Predicted sigmas of ``check`` in ``mode`` against those of ``target`` (windows mode)."""
    ratios: dict[str, float] = {}
    for triad in ("accel", "gyro"):
        planned = check.triads.get(triad)
        aimed = target.triads.get(triad)
        if aimed is None or not aimed.sigma:
            continue
        sigmas = (
            {}
            if planned is None
            else (planned.samples_sigma if mode == "samples" else planned.sigma)
        )
        for name, wanted in aimed.sigma.items():
            ratios[name] = sigmas[name] / wanted if name in sigmas else float("inf")
    if not ratios:
        raise ValueError("the target plan predicts no sigmas")
    K = {name: ratio for name, ratio in ratios.items() if ".K." in name}
    bias = {name: ratio for name, ratio in ratios.items() if ".b." in name}
    return TargetVerdict(
        mode,
        max(K.items(), key=lambda item: item[1]),
        max(bias.items(), key=lambda item: item[1]),
    )
