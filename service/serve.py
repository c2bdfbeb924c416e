"""``turncal serve``: the station service on uvicorn, for the life of the process.

It serves the bench of a station file, or the simulated bench (``turncal serve
--sim``): ``turncal sim`` as a child process (ACL turntable, an Xsens unit in
slot 1 and a VectorNav unit in slot 2 on loopback TCP, serials ``SIM_SERIALS``),
reached through the production drivers.
"""

from __future__ import annotations

import asyncio
import json
import signal
import tempfile
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from types import FrameType
from typing import Any, Literal

import uvicorn
from fastapi import FastAPI

from turncal.service.api.app import create_app
from turncal.service.plans.station_file import ServiceConfig, StationConfig, load_station
from turncal.service.sim.demo import SimulatorProcess, demo_station
from turncal.service.sim.simulator import sim_serials
from turncal.service.station.connections import apply_overrides, build_drivers
from turncal.service.station.engine import RunEngine
from turncal.service.store import Store
from turncal.service.store.runs import SlotRequest

SIM_SERIALS = {1: "0000A001", 2: "0000A002"}  # fixed, so that the README's example can name them
DEFAULT_SIM_SPEED = 100.0
LogLevel = Literal["critical", "error", "warning", "info", "debug"]
LogFormat = Literal["text", "json"]
ACCESS_FORMAT = '%(asctime)s %(client_addr)s "%(request_line)s" %(status_code)s'


class ServeError(RuntimeError):
    """The service could not start listening."""


@contextmanager
def simulated_bench(speed: float = DEFAULT_SIM_SPEED) -> Iterator[StationConfig]:
    """Run ``turncal sim`` for the demo station; yields the station pointed at it."""
    requests = [SlotRequest(slot, serial) for slot, serial in SIM_SERIALS.items()]
    with tempfile.TemporaryDirectory(prefix="turncal-serve-") as folder:
        station_file = Path(folder) / "station.toml"
        station_file.write_text(demo_station(speed, requests), encoding="utf-8")
        simulator = SimulatorProcess(station_file, Path(folder) / "truth.json")
        try:
            where = simulator.where
            imus = [f"{slot}={target}" for slot, target in where["imu"].items()]
            yield apply_overrides(load_station(station_file), where["turntable"], imus)
        finally:
            simulator.stop()


def build_engine(
    station: StationConfig,
    store: Store,
    raw_dir: Path | None = None,
) -> RunEngine:
    """The engine owning drivers for every slot of the station (not yet opened)."""
    drivers = build_drivers(station, sim_serials(station))
    return RunEngine(station, store, drivers, raw_dir=raw_dir)


def logging_config(
    level: LogLevel, access_log: bool, log_format: LogFormat = "text"
) -> dict[str, Any]:
    """Logging of the service, all on standard error (standard output has the ready line).

    turncal's and uvicorn's messages at ``level``; with ``access_log``, one line
    per request whatever the level: time, client, request line, status. ``json``:
    every line a JSON object (``log_lines.JsonLines``).
    """
    stream = {"class": "logging.StreamHandler", "stream": "ext://sys.stderr"}
    json_lines = {"()": "turncal.service.log_lines.JsonLines"}
    text = {
        "default": {"format": "%(asctime)s %(levelname)s %(name)s: %(message)s"},
        "access": {"()": "uvicorn.logging.AccessFormatter", "fmt": ACCESS_FORMAT},
    }
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": text if log_format == "text" else dict.fromkeys(text, json_lines),
        "handlers": {
            "default": stream | {"formatter": "default"},
            "access": stream | {"formatter": "access"},
        },
        "loggers": {
            "turncal": {"handlers": ["default"], "level": level.upper(), "propagate": False},
            "uvicorn": {"handlers": ["default"], "level": level.upper(), "propagate": False},
            "uvicorn.access": {
                "handlers": ["access"] if access_log else [],
                "level": "INFO" if access_log else "CRITICAL",
                "propagate": False,
            },
        },
    }


def base_url(server: uvicorn.Server) -> str:
    """``http://HOST:PORT`` of the first socket the server listens on."""
    host, port = server.servers[0].sockets[0].getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}"


class Service:
    """The app on a uvicorn server; ``run`` serves until ``stop`` or SIGTERM/SIGINT.

    Port 0 takes a free port; ``url`` is set once the server listens.
    """

    def __init__(
        self,
        app: FastAPI,
        host: str = "127.0.0.1",
        port: int = 8000,
        log_level: LogLevel = "warning",
        access_log: bool = False,
        log_format: LogFormat = "text",
    ) -> None:
        self.app = app
        limits: ServiceConfig = app.state.engine.station.service
        config = uvicorn.Config(
            app,
            host=host,
            port=port,
            log_config=logging_config(log_level, access_log, log_format),
            log_level=None,  # set by log_config, the access log apart
            access_log=access_log,
            lifespan="on",
            http="h11",  # its size limit covers the request line and headers together
            h11_max_incomplete_event_size=limits.max_header_bytes,
        )
        self.server = uvicorn.Server(config)
        self.url = ""

    async def _serve(self) -> None:
        """uvicorn's ``serve``; its exit at start-up (a port in use, a failed lifespan) as a
        ServeError: uvicorn logs the reason and calls ``sys.exit``."""
        try:
            await self.server.serve()
        except SystemExit:
            if self.server.started:
                raise
            config = self.server.config
            raise ServeError(
                f"the service could not start on {config.host}:{config.port}"
            ) from None

    async def run(self, on_ready: Callable[[dict[str, Any]], None]) -> None:
        """Serve; once listening, ``on_ready`` gets the ready line (url, station, interrupted)."""
        serving = asyncio.create_task(self._serve())
        while not self.server.started:  # uvicorn has no listening callback
            if serving.done():
                await serving
                raise ServeError("the service stopped before it was listening")
            await asyncio.sleep(0.02)
        self.url = base_url(self.server)
        engine: RunEngine = self.app.state.engine
        on_ready(
            {
                "url": self.url,
                "station": engine.station.name,
                "interrupted": list(self.app.state.interrupted),
            }
        )
        await serving

    def stop(self) -> None:
        """Ask the server to shut down (from any thread); the engine closes on the way out."""
        self.server.should_exit = True


def print_ready(line: dict[str, Any]) -> None:
    print(json.dumps(line), flush=True)


def exit_on_sigterm() -> None:
    """Make SIGTERM raise SystemExit, so that clean-up (the simulator child) runs.

    uvicorn catches SIGTERM for a graceful shutdown, then raises it again
    with the handler it found: the default one would end the process at once.
    """

    def leave(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, leave)


def serve(
    store: Store,
    raw_dir: Path | None,
    bench: AbstractContextManager[StationConfig],
    host: str,
    port: int,
    log_level: LogLevel = "warning",
    access_log: bool = True,
    log_format: LogFormat = "text",
) -> None:
    """``turncal serve`` on the station ``bench`` yields: the ready line, then serve until
    SIGTERM or SIGINT; the bench is left (a simulator child stopped) on the way out."""
    exit_on_sigterm()
    with bench as station:
        app = create_app(build_engine(station, store, raw_dir))
        service = Service(app, host, port, log_level, access_log, log_format)
        asyncio.run(service.run(print_ready))
