"""The run lifecycle's table: what it connects, and what it never does."""

from __future__ import annotations

import itertools

import pytest

from turncal.service.store.lifecycle import (
    ACTIVE_STATUSES,
    RUN_STATUSES,
    TERMINAL_STATUSES,
    TRANSITIONS,
    allowed,
    predecessors,
)


def test_every_state_is_in_the_table_and_is_active_or_terminal() -> None:
    assert set(TRANSITIONS) == set(RUN_STATUSES)
    assert set(ACTIVE_STATUSES) | set(TERMINAL_STATUSES) == set(RUN_STATUSES)
    assert not set(ACTIVE_STATUSES) & set(TERMINAL_STATUSES)


def test_only_failed_or_interrupted_runs_leave_a_terminal_state_and_only_to_be_queued() -> None:
    for state in TERMINAL_STATUSES:
        expected = {"queued"} if state in ("failed", "interrupted") else set()
        assert set(TRANSITIONS[state]) == expected, state


@pytest.mark.parametrize("state", ACTIVE_STATUSES)
def test_every_active_run_can_fail_be_aborted_and_be_interrupted(state: str) -> None:
    for ending in ("failed", "aborted", "interrupted"):
        assert allowed(state, ending)


def test_the_paths_of_a_run() -> None:
    """Completed, paused and resumed, aborted, interrupted and resumed: each a path."""
    paths = [
        ["queued", "running", "completed"],
        ["queued", "running", "pausing", "paused", "running", "completed"],
        ["queued", "running", "pausing", "running"],
        ["queued", "running", "aborting", "aborted"],
        ["queued", "running", "interrupted", "queued", "running", "completed"],
        ["queued", "running", "failed", "queued", "running", "completed"],
    ]
    for path in paths:
        for current, target in itertools.pairwise(path):
            assert allowed(current, target), (current, target)
    assert not allowed("queued", "completed")
    assert not allowed("paused", "pausing")
    assert not allowed("completed", "running")
    assert not allowed("nonsense", "running")


def test_predecessors_invert_the_table() -> None:
    for target in RUN_STATUSES:
        for state in RUN_STATUSES:
            assert (state in predecessors(target)) == allowed(state, target)
