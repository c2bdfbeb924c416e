"""A run's watch on the temperature chamber: read it every poll, keep the first fault.

Every ``poll_interval_s`` (host s) the chamber is read. A fault is kept in ``error``
for the sequencer's next check, which stops the run safely: the sensor input in
error, the air outside [``min_c``, ``max_c``], or no answer for longer than
``link_grace_s`` (the link is opened again meanwhile). ``readings`` counts the
reads; ``first`` and ``last`` are the run's first and latest states.
"""

from __future__ import annotations

import asyncio
import contextlib
import time

from turncal.drivers.chamber import Chamber, ChamberError, ChamberState
from turncal.service.plans.station_file import ChamberConfig


class ChamberFault(ChamberError):
    """The chamber is not safe to run in; the message says why."""


class ChamberWatch:
    """Reads ``chamber`` as ``config`` says while started."""

    def __init__(self, chamber: Chamber, config: ChamberConfig) -> None:
        self.chamber, self.config = chamber, config
        self.error: ChamberFault | None = None
        self.first: ChamberState | None = None
        self.last: ChamberState | None = None
        self.readings = 0
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> ChamberState:
        """Read the chamber once (a fault raises at once), then go on in the background."""
        self.first = self.last = await self._read()
        self._judge(self.last)
        if self.error is not None:
            raise self.error
        self._task = asyncio.create_task(self._watch())
        return self.last

    def summary(self) -> dict[str, object]:
        """What the run's journal keeps of the chamber: first and last air and set point."""
        states = {"first": self.first, "last": self.last}
        return {
            "readings": self.readings,
            **{
                name: None
                if state is None
                else {"temperature_c": state.temperature_c, "setpoint_c": state.setpoint_c}
                for name, state in states.items()
            },
            "fault": None if self.error is None else str(self.error),
        }

    async def stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    async def safe_state(self) -> str | None:
        """Conditioning off (retried once over a new link); None, or why it failed."""
        for attempt in range(2):
            try:
                if attempt:
                    with contextlib.suppress(Exception):
                        await self.chamber.close()
                    await asyncio.wait_for(self.chamber.connect(), self.config.timeout_s * 5)
                await asyncio.wait_for(self.chamber.safe_state(), self.config.timeout_s * 5)
                return None
            except (ChamberError, OSError, TimeoutError) as error:
                problem = f"chamber safe state failed: {error or type(error).__name__}"
        return problem

    async def _read(self) -> ChamberState:
        state = await asyncio.wait_for(self.chamber.state(), self.config.timeout_s * 5)
        self.readings += 1
        return state

    def _judge(self, state: ChamberState) -> None:
        low, high = self.config.min_c, self.config.max_c
        if state.input_error:
            self.error = ChamberFault(
                f"chamber sensor input in error (air reads {state.temperature_c:g} degC)"
            )
        elif not low <= state.temperature_c <= high:
            self.error = ChamberFault(
                f"chamber air at {state.temperature_c:g} degC, outside [{low:g}, {high:g}] degC"
            )

    async def _watch(self) -> None:
        down_since: float | None = None
        while self.error is None:
            await asyncio.sleep(self.config.poll_interval_s)
            try:
                if down_since is not None:
                    with contextlib.suppress(Exception):
                        await self.chamber.close()
                    await asyncio.wait_for(self.chamber.connect(), self.config.timeout_s * 5)
                self.last = await self._read()
            except (ChamberError, OSError, TimeoutError) as error:
                now = time.monotonic()
                down_since = now if down_since is None else down_since
                if now - down_since > self.config.link_grace_s:
                    reason = str(error) or type(error).__name__
                    self.error = ChamberFault(
                        f"chamber link down for {now - down_since:.1f} s: {reason}"
                    )
                continue
            down_since = None
            self._judge(self.last)
