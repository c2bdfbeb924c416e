"""Continuing a run that failed or was interrupted, after its last committed window.

A run that failed on a fault that has gone (a link that dropped, a drive alarm
that was cleared) or was interrupted (the service stopped) is queued again: the
slots that failed with it are pending again, a slot that failed alone (another
unit, no answer) stays failed, and the steps whose windows are committed are
skipped. Its profiles must be the ones it started with. Nothing committed is
rewritten.
"""

from __future__ import annotations

from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.profiles import Profile, ProfileError
from turncal.service.plans.search_path import SearchPath
from turncal.service.station.recorder import RunRecorder
from turncal.service.station.run_control import RunControl, RunHooks
from turncal.service.station.runner import (
    RUN_FAILED,
    RunContext,
    RunError,
    RunResult,
    refuse_if_busy,
    run_on_links,
)
from turncal.service.store import Store
from turncal.service.store.lifecycle import allowed
from turncal.service.store.runs import RunRecord


def recorded_profiles(run: RunRecord, search: SearchPath) -> list[Profile]:
    """The run's profiles loaded again; RunError when one changed since the run started."""
    names = run.request.profiles if run.request is not None else [p.name for p in run.profiles]
    try:
        profiles = [search.profile(name) for name in names]
    except ProfileError as error:
        raise RunError(f"run {run.id} cannot be resumed: {error}") from None
    changed = [
        ref.name
        for ref, profile in zip(run.profiles, profiles, strict=True)
        if ref.hash != profile.hash
    ]
    if changed or len(profiles) != len(run.profiles):
        raise RunError(
            f"run {run.id} cannot be resumed: its profiles changed since it started "
            f"({', '.join(changed)})"
        )
    return profiles


def reopen_run(store: Store, run_id: int, recorder: RunRecorder, actor: str) -> int:
    """Queue a failed or interrupted run again; how many of its steps are committed."""
    run = store.run(run_id)
    if not allowed(run.status, "queued"):
        raise RunError(
            f"run {run_id} is {run.status}: only a failed or interrupted run can be resumed"
        )
    for slot in run.slots:
        if slot.status == "failed" and (slot.reason or "").startswith(RUN_FAILED):
            recorder.slot(slot.slot, "pending")
    recorder.state("queued", f"resumed by {actor} after: {run.reason or run.status}")
    return len({window.sequence for window in store.windows(run_id)})


async def resume_run(
    context: RunContext,
    run_id: int,
    search: SearchPath,
    hooks: RunHooks | None = None,
    control: RunControl | None = None,
    actor: str = "the command line",
) -> RunResult:
    """The command line's resume: checks, queue again, connect, carry out, close."""
    refuse_if_busy(context)
    plan = accept_plan(recorded_profiles(context.store.run(run_id), search), context.station)
    skip = reopen_run(context.store, run_id, RunRecorder(context.store, run_id), actor)
    return await run_on_links(context, run_id, plan, hooks, control, skip)
