"""Commands that run until stopped: the station service (serve) and the simulated bench (sim)."""

from __future__ import annotations

import asyncio
import json
from contextlib import AbstractContextManager, nullcontext
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from turncal.service.cli.common import (
    FAULT,
    ConfigOption,
    DbOption,
    err_console,
    exit_codes,
    fail,
    opened_store,
    station_file,
)
from turncal.service.plans.station_file import StationConfig, load_station
from turncal.service.sim.simulator import serve_simulator
from turncal.service.station.connections import apply_overrides


class LogLevelName(StrEnum):
    """``serve.LogLevel``'s values, here so that parsing options does not load the web stack."""

    critical = "critical"
    error = "error"
    warning = "warning"
    info = "info"
    debug = "debug"


class LogFormatName(StrEnum):
    """``serve.LogFormat``'s values."""

    text = "text"
    json = "json"


def serve(
    config: ConfigOption = None,
    sim: Annotated[
        bool, typer.Option("--sim", help="Serve the simulated bench (a turncal sim process).")
    ] = False,
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on; 0 takes a free one.")] = 8000,
    speed: Annotated[
        float | None, typer.Option(help="Simulated-bench speed-up (default 100; with --sim).")
    ] = None,
    turntable: Annotated[str | None, typer.Option(help="DRIVER+URL override.")] = None,
    imu: Annotated[list[str] | None, typer.Option(help="SLOT=FORMAT+URL override.")] = None,
    db: DbOption = None,
    log_level: Annotated[
        LogLevelName, typer.Option(case_sensitive=False, help="Level of the logs (on stderr).")
    ] = LogLevelName.warning,
    access_log: Annotated[
        bool, typer.Option(help="One line per request on stderr: client, request, status.")
    ] = True,
    log_format: Annotated[
        LogFormatName,
        typer.Option(case_sensitive=False, help="text, or json: one JSON object per line."),
    ] = LogFormatName.text,
) -> None:
    """Serve the REST API (OpenAPI at /docs) until SIGTERM or Ctrl-C.

    The first line printed is JSON: the service's url, the station name and the
    runs found interrupted at start-up. Logs and the access log go to stderr.
    """
    # Imported here: the web stack stays out of the other commands (``turncal sim`` above all).
    from turncal.service.serve import DEFAULT_SIM_SPEED, ServeError, simulated_bench
    from turncal.service.serve import serve as serve_station

    with exit_codes():
        chosen = station_file(config, sim, speed, bool(turntable or imu))
        bench: AbstractContextManager[StationConfig]
        if chosen is None:
            bench = simulated_bench(DEFAULT_SIM_SPEED if speed is None else speed)
        else:
            bench = nullcontext(apply_overrides(load_station(chosen), turntable, imu or []))
        with opened_store(db) as (store, raw_dir):
            try:
                serve_station(
                    store,
                    raw_dir,
                    bench,
                    host,
                    port,
                    log_level.value,
                    access_log,
                    log_format.value,
                )
            except ServeError as error:
                fail(str(error), FAULT)


def sim(
    config: Annotated[
        Path,
        typer.Option(envvar="TURNCAL_CONFIG", help="Station TOML: ports, formats, site, limits."),
    ],
    speed: Annotated[float | None, typer.Option(help="Speed-up over real time.")] = None,
    pty: Annotated[bool, typer.Option(help="Serve the turntable on a pty too.")] = False,
    truth: Annotated[Path | None, typer.Option(help="Write the units' truth here on exit.")] = None,
    lifeline: Annotated[
        bool,
        typer.Option(
            help="Also stop when standard input closes (the parent that started it died)."
        ),
    ] = False,
) -> None:
    """Serve the simulated bench: ACL turntable and IMUs on TCP, until Ctrl-C.

    The first line printed is JSON: where each device listens, as DRIVER+URL,
    and the serial of each simulated unit.
    """
    with exit_codes():
        station = load_station(config)
        if speed is not None:
            station = station.model_copy(
                update={"sim": station.sim.model_copy(update={"speed": speed})}
            )

        def ready(where: dict[str, Any]) -> None:
            print(json.dumps(where), flush=True)
            for slot, target in where["imu"].items():
                err_console.print(f"slot {slot}: {target}  serial {where['serials'][slot]}")
            err_console.print(f"turntable: {where['turntable']}  speed {where['speed']:g}x")

        asyncio.run(serve_simulator(station, pty, ready, truth, lifeline=lifeline))
