"""A run in a temperature chamber: the run watches it and stops safely on its faults.

The simulated Watlow F4T (``turncal sim``'s, in this process) is read by the
production driver over TCP while the verify plan runs on the ACL table: a sensor
fault or a link down beyond its grace stops the run, the table safely stopped,
the chamber's conditioning off and the windows kept; a short link cut is ridden
through; a chamber already in fault refuses the run before the table moves."""

import asyncio
from collections.abc import Callable

import pytest

from turncal.drivers.sim.faults import Faults
from turncal.drivers.sim.servers import ImuFormat, SimServers
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.search_path import load_profile
from turncal.service.plans.station_file import (
    ChamberConfig,
    SimChamberConfig,
    StationConfig,
)
from turncal.service.sim.simulator import wire_station
from turncal.service.station.connections import build_drivers
from turncal.service.station.run_control import Progress, RunHooks
from turncal.service.station.runner import RunContext, RunError, RunResult, execute_run
from turncal.service.station.simulated_bench import build_bench
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

pytestmark = pytest.mark.system  # whole calibrations over the wire
SERIALS = {1: "0388A1F2"}
FORMATS: dict[int, ImuFormat] = {1: "xsens"}
SPEED = 50.0


def station(urls: dict[str, object] | None = None, grace_s: float = 1.0) -> StationConfig:
    base = wire_station(SPEED, FORMATS, urls)
    sim = base.sim.model_copy(update={"chamber": SimChamberConfig()})
    url = str(urls["chamber"]) if urls else "socket://127.0.0.1:0"
    chamber = ChamberConfig(url=url, poll_interval_s=0.1, link_grace_s=grace_s, timeout_s=0.5)
    return base.model_copy(update={"sim": sim, "chamber": chamber})


def run_in_chamber(
    store: Store, react: Callable[[Faults, Progress], None], grace_s: float = 1.0
) -> tuple[RunResult | RunError, bool, bool]:
    """The verify plan on slot 1; (result, the chamber conditioning at the end, the table's
    interlock left closed: the last interlock command the table got was to close it)."""
    bench = build_bench(station(), SERIALS)

    async def go() -> RunResult | RunError:
        faults = Faults()
        servers = SimServers(bench, faults, formats=FORMATS)
        urls = await servers.start()
        config = station(dict(urls), grace_s)
        assert bench.chamber is not None
        bench.chamber.command(bench.now(), 23.0, None, True)  # conditioning, at room temperature
        drivers = build_drivers(config, SERIALS)
        try:
            return await execute_run(
                RunContext(config, drivers, store),
                [SlotRequest(1, SERIALS[1], "L", "P")],
                accept_plan([load_profile("verify")], config),
                RunHooks(progress=lambda progress: react(faults, progress)),
            )
        except RunError as error:
            return error
        finally:
            await servers.stop()

    result = asyncio.run(go())
    assert bench.chamber is not None
    interlock = [c.name for c in bench.commands if c.name.endswith("_interlock")]
    return result, bench.chamber.conditioning, interlock[-1] == "close_interlock"


def at_step(step: int, action: Callable[[Faults], None]) -> Callable[[Faults, Progress], None]:
    done: list[int] = []

    def react(faults: Faults, progress: Progress) -> None:
        if progress.step == step and progress.phase == "recording" and not done:
            done.append(step)
            action(faults)

    return react


def test_a_sensor_fault_stops_the_run_and_the_chamber(store: Store) -> None:
    result, conditioning, interlock = run_in_chamber(
        store, at_step(3, lambda faults: setattr(faults, "chamber_input_error", True))
    )
    assert isinstance(result, RunError) and "chamber sensor input in error" in str(result)
    assert not conditioning and not interlock
    (run,) = store.runs()
    assert run.status == "failed" and len(store.windows(run.id)) >= 2
    (summary,) = [e["data"] for e in store.events(run.id) if e["kind"] == "chamber"]
    assert "sensor input in error" in summary["fault"] and summary["readings"] >= 2


def test_a_chamber_link_down_beyond_its_grace_stops_the_run(store: Store) -> None:
    result, _, interlock = run_in_chamber(
        store, at_step(3, lambda faults: setattr(faults, "drop_chamber_link", True)), grace_s=0.5
    )
    assert isinstance(result, RunError) and "chamber link down for" in str(result)
    assert not interlock


def test_a_short_chamber_link_cut_is_ridden_through(store: Store) -> None:
    def cut(faults: Faults) -> None:
        faults.drop_chamber_link = True
        asyncio.get_running_loop().call_later(0.3, setattr, faults, "drop_chamber_link", False)

    result, conditioning, _ = run_in_chamber(store, at_step(3, cut), grace_s=5.0)
    assert isinstance(result, RunResult), result
    assert conditioning  # no fault: the chamber was left as it was


def test_a_chamber_in_fault_refuses_the_run_before_the_table_moves(store: Store) -> None:
    def never(faults: Faults, progress: Progress) -> None:
        raise AssertionError(f"the run went on to {progress}")

    bench = build_bench(station(), SERIALS)

    async def go() -> RunError:
        faults = Faults(chamber_input_error=True)
        servers = SimServers(bench, faults, formats=FORMATS)
        urls = await servers.start()
        config = station(dict(urls))
        drivers = build_drivers(config, SERIALS)
        try:
            with pytest.raises(RunError) as refused:
                await execute_run(
                    RunContext(config, drivers, store),
                    [SlotRequest(1, SERIALS[1], "L", "P")],
                    accept_plan([load_profile("verify")], config),
                    RunHooks(progress=never),
                )
            return refused.value
        finally:
            await servers.stop()

    error = asyncio.run(go())
    assert "chamber sensor input in error" in str(error)
    assert [c.name for c in bench.commands] == ["open_interlock"]  # the safe stop, no more
    (run,) = store.runs()
    assert store.windows(run.id) == []
