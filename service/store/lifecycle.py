"""The run lifecycle: its states and the one table of the moves between them.

The store refuses a move that is not in ``TRANSITIONS`` (in the same
transaction that makes it), the engine asks ``allowed`` before it acts, and the
API answers a refused move with 409 naming both states. See docs/design.md
section 7.

    queued -> running -> completed
       |         |-> pausing -> paused -> running (resumed)
       |         |      \\-> running (pause cancelled)
       |         \\-> aborting -> aborted
       \\-> any active state -> failed | aborted | interrupted
                                   failed | interrupted -> queued (resumed)

A run can still complete or fail while a pause or an abort is on its way to
the next checkpoint, so those moves are in the table too.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal, get_args

RunStatus = Literal[
    "queued",
    "running",
    "pausing",
    "paused",
    "aborting",
    "aborted",
    "completed",
    "failed",
    "interrupted",
]
RUN_STATUSES: tuple[RunStatus, ...] = get_args(RunStatus)

SlotStatus = Literal["pending", "running", "completed", "failed"]
SLOT_STATUSES: tuple[SlotStatus, ...] = get_args(SlotStatus)

_ENDINGS: tuple[RunStatus, ...] = ("failed", "aborted", "interrupted")


def _moves(*states: RunStatus) -> frozenset[RunStatus]:
    return frozenset(states)


TRANSITIONS: Mapping[RunStatus, frozenset[RunStatus]] = {
    "queued": _moves("running", "aborting", *_ENDINGS),
    "running": _moves("pausing", "aborting", "completed", *_ENDINGS),
    "pausing": _moves("paused", "running", "aborting", "completed", *_ENDINGS),
    "paused": _moves("running", "aborting", *_ENDINGS),
    "aborting": _moves("completed", *_ENDINGS),
    "aborted": _moves(),
    "completed": _moves(),
    "failed": _moves("queued"),
    "interrupted": _moves("queued"),
}
"""For each state, the states a run may move to from it."""

ACTIVE_STATUSES: tuple[RunStatus, ...] = ("queued", "running", "pausing", "paused", "aborting")
"""States in which a run holds (or is about to hold) the table."""

TERMINAL_STATUSES: tuple[RunStatus, ...] = ("aborted", "completed", "failed", "interrupted")
"""States in which a run holds nothing; a failed or an interrupted run can be resumed."""


class TransitionRefused(Exception):
    """A run was asked to move between two states the lifecycle does not connect."""

    def __init__(self, run_id: int, current: str, target: str) -> None:
        super().__init__(f"run {run_id} cannot move from {current} to {target}")
        self.run_id = run_id
        self.current = current
        self.target = target


def allowed(current: str, target: str) -> bool:
    """True when a run in ``current`` may move to ``target``."""
    return any(state == current and target in moves for state, moves in TRANSITIONS.items())


def predecessors(target: RunStatus) -> tuple[RunStatus, ...]:
    """The states from which a run may move to ``target``."""
    return tuple(state for state, moves in TRANSITIONS.items() if target in moves)
