"""A short plan (profile files written to a folder) that calibrates both triads in seconds."""

from __future__ import annotations

from pathlib import Path

from turncal.service.plans.profiles import Profile, load_profile_file

HANG_S = 120.0  # a wait this long has hung: fail instead of waiting on
SHORT_PLAN = {
    "short-accel": """\
name: short-accel
description: Eight static orientations at two headings, short dwell (tests).
defaults: {dwell_s: 8.0, settle_s: 1.0}
steps:
  - static_product:
      outer_deg: [0, 180]
      middle_inner_deg: [[0, 0], [0, 90], [90, 0], [-90, 0]]
""",
    "short-gyro": """\
name: short-gyro
description: Each axis alone at +/-100 deg/s from angles zero, short dwell (tests).
defaults: {dwell_s: 8.0, spin_up_s: 2.0}
steps:
  - rate: {rates_deg_s: [100, 0, 0]}
  - rate: {rates_deg_s: [-100, 0, 0]}
  - rate: {rates_deg_s: [0, 100, 0]}
  - rate: {rates_deg_s: [0, -100, 0]}
  - rate: {rates_deg_s: [0, 0, 100]}
  - rate: {rates_deg_s: [0, 0, -100]}
""",
}


def write_short_plan(folder: Path) -> list[str]:
    """Write the short plan's profile files into ``folder``; their names, in run order."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in SHORT_PLAN.items():
        (folder / f"{name}.yaml").write_text(text, encoding="utf-8")
    return list(SHORT_PLAN)


def short_plan(folder: Path) -> list[Profile]:
    return [load_profile_file(folder / f"{name}.yaml") for name in write_short_plan(folder)]
