"""The Python client against the station service: typed runs, problems as exceptions,
pages followed, and a run's events read through a connection cut twice."""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Iterator

import pytest

from tests.support.service import SPEED, LiveService, running_service, start_body
from turncal.client import (
    Conflict,
    Forbidden,
    NotFound,
    Refused,
    TurncalClient,
    Unauthorized,
)
from turncal.service.serve import SIM_SERIALS, simulated_bench

PROFILES = start_body()["profiles"]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    folder = tmp_path_factory.mktemp("client")
    with simulated_bench(SPEED) as station, running_service(station, folder) as service:
        yield service


class CuttingProxy:
    """A TCP proxy on loopback to ``target``; ``cut()`` closes every connection through it."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.sockets: list[socket.socket] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            upstream = socket.create_connection(self.target)
            with self.lock:
                self.sockets += [client, upstream]
            for source, sink in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(source, sink), daemon=True).start()

    @staticmethod
    def _pump(source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(65536):
                sink.sendall(data)
        except OSError:
            pass
        finally:
            for end in (source, sink):
                with contextlib.suppress(OSError):
                    end.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        with self.lock:
            cut, self.sockets = self.sockets, []
        for end in cut:
            with contextlib.suppress(OSError):
                end.shutdown(socket.SHUT_RDWR)
            end.close()

    def close(self) -> None:
        self.listener.close()
        self.cut()


def test_a_runs_events_come_through_two_cut_connections_none_lost_none_twice(
    live: LiveService,
) -> None:
    host, port = live.url.removeprefix("http://").split(":")
    proxy = CuttingProxy((host, int(port)))
    try:
        with TurncalClient(f"http://127.0.0.1:{proxy.port}", live.keys["station"]) as line:
            run = line.start_run(SIM_SERIALS, "L-CLIENT", "SIM-IMU", PROFILES)
            journaled: list[int] = []
            states = 0  # the run's state opens each (re)connected stream and closes the last
            for event in line.events(run.id):
                if event.name == "state" and event.id is None:
                    states += 1
                if event.id is not None:
                    journaled.append(event.id)
                if event.name == "window" and len(journaled) in (6, 20):
                    proxy.cut()
            final = line.run(run.id)
    finally:
        proxy.close()
    assert final.status == "completed", final
    assert states == 3 + 1
    journal = live.store.events(run.id)
    before = journal[: len(journal) - len(journaled)]  # before the first stream opened
    assert journaled == [row["id"] for row in journal[len(before) :]]
    assert {row["kind"] for row in before} <= {"state", "slot"}  # what its opening state shows
    assert all(slot.calibration is not None for slot in final.slots)


def test_refusals_are_exceptions_with_their_problem(live: LiveService) -> None:
    with TurncalClient(live.url, live.keys["station"]) as line:
        with pytest.raises(NotFound) as missing:
            line.run(99_999)
        with pytest.raises(Refused) as refused:
            line.start_run({1: "0000A001"}, "L", "SIM-IMU", ["no-such-profile"])
        with pytest.raises(Forbidden):
            line.abort(1)
    with (
        TurncalClient(live.url, "tc_00000000_not-a-key") as stranger,
        pytest.raises(Unauthorized),
    ):
        next(stranger.runs())
    assert missing.value.kind == "unknown-run" and missing.value.problem["run_id"] == 99_999
    assert "no-such-profile" in refused.value.detail


def test_a_busy_table_is_a_conflict_naming_the_run(live: LiveService) -> None:
    with TurncalClient(live.url, live.keys["station"]) as line:
        run = line.start_run(SIM_SERIALS, "L-BUSY", "SIM-IMU", PROFILES)
        try:
            with pytest.raises(Conflict) as busy:
                line.start_run(SIM_SERIALS, "L-BUSY", "SIM-IMU", PROFILES)
        finally:
            with TurncalClient(live.url, live.keys["technician"]) as technician:
                technician.abort(run.id)
    assert busy.value.problem["run_id"] == run.id


def test_lists_iterate_across_pages_and_calibrations_are_typed(live: LiveService) -> None:
    with TurncalClient(live.url, live.keys["station"]) as line:
        runs = list(line.runs(page_size=1))
        units = {unit.serial: unit for unit in line.units(page_size=1)}
        serial = next(s for s, unit in units.items() if unit.active_version is not None)
        calibration = line.calibration(serial)
        exported = line.export(serial, calibration.version, "csv")
    assert [run.id for run in runs] == sorted((run.id for run in runs), reverse=True)
    assert len(runs) == len(live.store.runs())
    assert set(units) == {unit["serial"] for unit in live.store.units()}
    assert calibration.params["gyro.K.xx"].unit == "1" and calibration.active
    assert exported.startswith(b"parameter,estimate,sigma")
