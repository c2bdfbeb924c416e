"""The one check every run passes before anything moves; its ``CheckedPlan`` travels
with the run.

A plan is refused when the plan check (``design.py``) finds a limit or rank problem,
a triad without windows, a parameter the plan leaves undetermined in the run's solver
mode, or, for a run that names a part, predicted sigmas or conditions above the part's
limits at the noise the part states. A plan whose profiles name a chamber temperature
needs a station with a chamber, set points inside its ``[min_c, max_c]``, and one set
point per run (a run's calibration is solved at one temperature).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from turncal.service.calibration.units import report_scale
from turncal.service.plans.design import DEG, G_STANDARD, NoiseSpec, PlanCheck, check_plan
from turncal.service.plans.parts import PartLimits
from turncal.service.plans.profiles import Profile, combined_hash, predict_step_durations
from turncal.service.plans.station_file import StationConfig


class PlanRefused(ValueError):
    """A plan that must not run; the message lists every reason."""


@dataclass(frozen=True)
class CheckedPlan:
    """Profiles that passed the plan check on a station, with each step's predicted time.

    ``step_durations_s[p][s]`` is the predicted motion-and-dwell time (s) of
    step ``s`` of profile ``p``; it bounds that step's motion and weighs progress.
    """

    profiles: tuple[Profile, ...]
    step_durations_s: tuple[tuple[float, ...], ...]
    check: PlanCheck

    @property
    def steps(self) -> int:
        """Steps over all profiles."""
        return sum(len(profile.steps) for profile in self.profiles)

    @property
    def predicted_s(self) -> list[float]:
        """Every step's predicted time (s), in run order."""
        return [duration for durations in self.step_durations_s for duration in durations]

    @property
    def profile_hash(self) -> str:
        return combined_hash(self.profiles)


UNDETERMINED: Final = {"accel.b": 10.0, "gyro.b": 360.0, "K.diag": 10_000.0, "K.off": 10.0}
"""Predicted sigmas (report units: mg, deg/h, ppm, mrad) beyond which a plan is refused
whatever the part: it does not determine that parameter."""


def _limit_of(name: str) -> float:
    triad, kind, element = name.split(".")
    if kind == "b":
        return UNDETERMINED[f"{triad}.b"]
    return UNDETERMINED["K.diag" if element[0] == element[1] else "K.off"]


def undetermined(check: PlanCheck, mode: str) -> list[str]:
    """Parameters the plan leaves undetermined in ``mode`` (predicted sigma above
    ``UNDETERMINED``): the plan cannot calibrate them however it is solved."""
    problems = []
    for design in check.triads.values():
        if design is None:
            continue
        for name, sigma in (design.samples_sigma if mode == "samples" else design.sigma).items():
            if sigma > _limit_of(name):
                unit = report_scale(name)[1]
                problems.append(
                    f"{name} is not determined by this plan ({mode} mode): predicted sigma "
                    f"{sigma:.4g} {unit}, above {_limit_of(name):g} {unit}"
                )
    return problems


def part_problems(check: PlanCheck, part: PartLimits, mode: str) -> list[str]:
    """Where the plan's predicted sigmas (in ``mode``) or conditions exceed the part's
    limits on them: the calibration would fail its verdict before a window is taken."""
    problems = []
    for name, high in part.sigma_max.items():
        design = check.triads.get(name.split(".")[0])
        if design is None:
            continue
        sigmas = design.samples_sigma if mode == "samples" else design.sigma
        if name in sigmas and sigmas[name] > high:
            unit = report_scale(name)[1]
            problems.append(
                f"predicted sigma of {name} {sigmas[name]:.4g} {unit} is above part "
                f"{part.part}'s limit {high:g} {unit} ({mode} mode)"
            )
    for triad, high in part.condition_max.items():
        design = check.triads.get(triad)
        if design is not None and design.condition > high:
            problems.append(
                f"{triad} condition {design.condition:.3g} is above part {part.part}'s limit "
                f"{high:g}"
            )
    return problems


def _noise_of(part: PartLimits | None) -> NoiseSpec | None:
    """The part's stated white noise as a noise spec (unstated triads at the defaults)."""
    if part is None:
        return None
    defaults = NoiseSpec()
    accel, gyro = part.noise.get("accel"), part.noise.get("gyro")
    accel_density = None if accel is None else accel.white_density
    gyro_density = None if gyro is None else gyro.white_density
    return NoiseSpec(
        defaults.accel_ug if accel_density is None else accel_density / (1e-6 * G_STANDARD),
        defaults.gyro_dps if gyro_density is None else gyro_density / DEG,
    )


def temperature_problems(profiles: Sequence[Profile], station: StationConfig) -> list[str]:
    """Why the profiles' chamber temperatures cannot run on ``station`` (empty: they can)."""
    named = [(p.name, p.temperature.set_point_c) for p in profiles if p.temperature is not None]
    if not named:
        return []
    chamber = station.chamber
    if chamber is None:
        return [
            f"profile {name} sets {value:g} degC: the station has no [chamber]"
            for name, value in named
        ]
    problems = [
        f"profile {name} sets {value:g} degC, outside the chamber's "
        f"[{chamber.min_c:g}, {chamber.max_c:g}] degC"
        for name, value in named
        if not chamber.min_c <= value <= chamber.max_c
    ]
    if len({value for _, value in named}) > 1:
        listed = ", ".join(f"{name} at {value:g} degC" for name, value in named)
        problems.append(f"one set point per run, got {listed}")
    return problems


def accept_plan(
    profiles: Sequence[Profile], station: StationConfig, part: PartLimits | None = None
) -> CheckedPlan:
    """The plan, checked once for a run: limits, rank, windows for both triads, every
    parameter determined (``UNDETERMINED``) in the station's solver mode, and with ``part``
    its predicted sigmas and conditions against the part's limits."""
    check = check_plan(profiles, station, _noise_of(part))
    missing = [f"{triad}: no windows in the plan" for triad, d in check.triads.items() if d is None]
    problems = check.errors + missing + temperature_problems(profiles, station)
    if not problems:
        problems += undetermined(check, station.solver.mode)
        if problems and station.solver.mode == "windows" and not undetermined(check, "samples"):
            problems.append("the samples mode determines every parameter (--mode samples)")
    if part is not None and not problems:
        problems += part_problems(check, part, station.solver.mode)
    if problems:
        raise PlanRefused("plan refused: " + "; ".join(problems))
    limits = station.turntable.limits
    durations = tuple(tuple(predict_step_durations(p, limits)) for p in profiles)
    return CheckedPlan(tuple(profiles), durations, check)
