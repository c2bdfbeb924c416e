"""Commands that calibrate: demo, run, solve, and the plan's parts (profiles, part limits)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from turncal.service.calibration.records import SOLVER_MODES, SolverMode
from turncal.service.cli.common import (
    FAILED,
    ConfigOption,
    DbOption,
    JsonOption,
    ModeOption,
    UsageError,
    console,
    err_console,
    exit_codes,
    opened_store,
    results_console,
    station_file,
)
from turncal.service.cli.output import (
    check_json_target,
    listing_lines,
    print_units,
    progress_bar,
    progress_printer,
    result_json,
    run_exit_code,
    sigma_table,
    verdict_line,
    write_json,
)
from turncal.service.cli.thermal_demo import thermal_demo
from turncal.service.plans.acceptance import accept_plan
from turncal.service.plans.design import NoiseSpec, check_plan
from turncal.service.plans.search_path import SearchPath, load_profile
from turncal.service.plans.station_file import StationConfig, default_sim_station, load_station
from turncal.service.plans.targets import PAPER_PLANS, compare
from turncal.service.sim.demo import run_demo
from turncal.service.station.connections import apply_overrides, build_drivers
from turncal.service.station.resume import resume_run
from turncal.service.station.run_control import RunHooks
from turncal.service.station.runner import (
    RunContext,
    RunResult,
    execute_run,
    recorded_station,
    solve_run,
)
from turncal.service.station.simulated_bench import bench_truths
from turncal.service.store.lifecycle import allowed
from turncal.service.store.runs import SlotRequest

profile_app = typer.Typer(help="Motion profiles.", no_args_is_help=True)
parts_app = typer.Typer(help="Part limits.", no_args_is_help=True)


def demo(
    speed: Annotated[float, typer.Option(help="Simulated-bench speed-up over real time.")] = 100.0,
    thermal: Annotated[
        bool,
        typer.Option(
            "--thermal", help="Calibrate at five chamber set points and fit each parameter over T."
        ),
    ] = False,
    json_out: JsonOption = None,
    db: DbOption = None,
) -> None:
    """Calibrate two simulated units with paper-accel-72 and paper-gyro-21 (--thermal:
    with accel-24 and gyro-quick at each of five chamber set points, then their thermal
    models against the simulated truth)."""
    out = results_console(json_out)
    with exit_codes():
        check_json_target(json_out)
        if thermal:
            thermal_demo(out, speed, json_out, db)
            return
        with opened_store(db) as (store, raw_dir), progress_bar() as progress:
            result, truths = asyncio.run(
                run_demo(store, raw_dir, speed, progress_printer(progress))
            )
            serials = {slot.slot: slot.serial for slot in store.run(result.run_id).slots}
        print_units(out, result, truths)
        worst = max(
            abs(v.estimate - truths[slot][name]) / v.sigma
            for slot, record in result.calibrations.items()
            for name, v in record.params.items()
        )
        out.print(
            f"run {result.run_id}: worst |error|/sigma {worst:.2f}; "
            f"wall time {result.wall_s:.1f} s "
            f"for {result.dwell_s:.0f} s of windows ({result.samples} samples)"
        )
        write_json(json_out, result_json(result, serials, truths))
        for lot in sorted(set(result.lots.values())):
            where = f" --db {db}" if db else ""
            command = f"turncal report --lot {lot} --format pdf{where}"
            out.print(f"lot {lot} report: {command}", soft_wrap=True, highlight=False)
        raise typer.Exit(run_exit_code(result))


def parse_serials(serials: list[str]) -> dict[int, str]:
    """``SLOT=SERIAL`` options as a slot -> serial map."""
    parsed: dict[int, str] = {}
    for item in serials:
        slot, _, serial = item.partition("=")
        if not slot.isdigit() or not serial:
            raise UsageError(f"--serial {item!r}: expected SLOT=SERIAL, e.g. 1=0388A1F2")
        if int(slot) in parsed:
            raise UsageError(f"--serial: slot {slot} given twice")
        parsed[int(slot)] = serial
    return parsed


def simulated_station(slots: int, speed: float | None) -> StationConfig:
    """The in-process simulated bench with ``slots`` slots, at ``speed`` if given."""
    station = default_sim_station(slots)
    if speed is None:
        return station
    return station.model_copy(update={"sim": station.sim.model_copy(update={"speed": speed})})


def run(
    profile: Annotated[
        list[str] | None, typer.Option("--profile", help="Profile name or YAML file (repeatable).")
    ] = None,
    serial: Annotated[
        list[str] | None, typer.Option("--serial", help="SLOT=SERIAL (repeatable).")
    ] = None,
    config: ConfigOption = None,
    sim: Annotated[
        bool, typer.Option("--sim", help="Run on the in-process simulated bench.")
    ] = False,
    speed: Annotated[
        float | None, typer.Option(help="Simulated-bench speed-up (default 100; with --sim).")
    ] = None,
    turntable: Annotated[str | None, typer.Option(help="DRIVER+URL override.")] = None,
    imu: Annotated[list[str] | None, typer.Option(help="SLOT=FORMAT+URL override.")] = None,
    lot: Annotated[str, typer.Option(help="Lot of the units.")] = "",
    part: Annotated[
        str, typer.Option(help="Part number of the units (judged against its limits file).")
    ] = "",
    mode: ModeOption = None,
    resume: Annotated[
        int | None,
        typer.Option(
            metavar="RUN_ID",
            help="Continue a failed or interrupted run after its last committed window, "
            "with the profiles and units it recorded (no --profile, --serial, --lot, --part).",
        ),
    ] = None,
    json_out: JsonOption = None,
    db: DbOption = None,
) -> None:
    """Calibrate the units in the given slots, on the station's table and IMUs."""
    out = results_console(json_out)
    with exit_codes():
        check_json_target(json_out)
        if resume is not None:
            if profile or serial or lot or part:
                raise UsageError(
                    f"--resume {resume} continues the run with its recorded profiles and "
                    "units: give no --profile, --serial, --lot or --part"
                )
            chosen = station_file(config, sim, speed, bool(turntable or imu))
            result, serials, truths = continue_run(resume, chosen, speed, turntable, imu, mode, db)
        else:
            if not profile or not serial:
                raise UsageError("give --profile and --serial (or --resume RUN_ID)")
            serials = parse_serials(serial)
            chosen = station_file(config, sim, speed, bool(turntable or imu))
            station = chosen_station(chosen, max(serials), speed, turntable, imu).with_solver_mode(
                mode
            )
            search = SearchPath.of(station)
            # an unknown or invalid part file is refused before anything moves, and so is a
            # plan whose predicted sigmas the part's limits would fail
            limits = search.part(part) if part else None
            plan = accept_plan([load_profile(name, search) for name in profile], station, limits)
            requests = [SlotRequest(slot, s, lot, part) for slot, s in sorted(serials.items())]
            drivers = build_drivers(station, serials)
            with opened_store(db) as (store, raw_dir), progress_bar() as progress:
                context = RunContext(
                    station, drivers, store, raw_dir, search.part if part else None
                )
                hooks = RunHooks(progress=progress_printer(progress))
                result = asyncio.run(execute_run(context, requests, plan, hooks))
                bench = drivers.bench
                truths = None if bench is None else bench_truths(bench, store, result.run_id)
        print_units(out, result, truths)
        write_json(json_out, result_json(result, serials, truths))
        raise typer.Exit(run_exit_code(result))


def chosen_station(
    chosen: Path | None,
    slots: int,
    speed: float | None,
    turntable: str | None,
    imu: list[str] | None,
) -> StationConfig:
    """The station file with its overrides, or the in-process simulated bench (None)."""
    if chosen is None:
        return simulated_station(slots, speed)
    return apply_overrides(load_station(chosen), turntable, imu or [])


def continue_run(
    run_id: int,
    chosen: Path | None,
    speed: float | None,
    turntable: str | None,
    imu: list[str] | None,
    mode: SolverMode | None,
    db: str | None,
) -> tuple[RunResult, dict[int, str], dict[int, dict[str, float]] | None]:
    """``turncal run --resume``: the stored run continued on this station (in the solver mode
    it recorded unless ``mode`` says otherwise)."""
    with opened_store(db, existing=True) as (store, raw_dir):
        record = store.run(run_id)
        if not allowed(record.status, "queued"):
            raise UsageError(
                f"run {run_id} is {record.status}: only a failed or interrupted run can be resumed"
            )
        serials = {slot.slot: slot.serial for slot in record.slots}
        station = chosen_station(chosen, max(serials), speed, turntable, imu)
        station = station.with_solver_mode(mode or recorded_station(record).solver.mode)
        if station.name != record.station:
            raise UsageError(
                f"run {run_id} ran on station {record.station!r}; this station file is "
                f"{station.name!r}"
            )
        search = SearchPath.of(station)
        drivers = build_drivers(station, serials)
        context = RunContext(station, drivers, store, raw_dir, search.part if record.part else None)
        with progress_bar() as progress:
            hooks = RunHooks(progress=progress_printer(progress))
            result = asyncio.run(resume_run(context, run_id, search, hooks))
        bench = drivers.bench
        truths = None if bench is None else bench_truths(bench, store, run_id)
    return result, serials, truths


def solve(run_id: int, mode: ModeOption = None, db: DbOption = None) -> None:
    """Solve a stored run again: a new calibration version for each of its units."""
    with exit_codes(), opened_store(db, existing=True) as (store, _):
        search = SearchPath.of(recorded_station(store.run(run_id)))
        for slot, record in solve_run(store, run_id, search.part, mode).items():
            console.print(
                f"slot {slot}: unit {record.serial} calibration v{record.version} "
                f"({record.solver_mode} mode)"
            )


@profile_app.command("check")
def profile_check(
    profiles: Annotated[list[str], typer.Argument(help="Profile names or YAML files.")],
    imu_noise: Annotated[
        str, typer.Option("--imu-noise", help="e.g. accel_ug=100,gyro_dps=0.005 (per sqrt(Hz)).")
    ] = "",
    target: Annotated[
        str | None,
        typer.Option(
            help="'paper' (its two plans, window means) or PROFILE+PROFILE: does this plan "
            "reach that precision? Exit 1 if not, in the station's (or --mode's) mode."
        ),
    ] = None,
    mode: ModeOption = None,
    config: ConfigOption = None,
) -> None:
    """Predict rank, condition, parameter sigmas (both solver modes) and run time before
    anything moves."""
    with exit_codes():
        station = (load_station(config) if config else default_sim_station()).with_solver_mode(mode)
        search = SearchPath.of(station)
        noise = NoiseSpec.parse(imu_noise)
        check = check_plan([load_profile(name, search) for name in profiles], station, noise)
        goal = None
        if target is not None:
            names = PAPER_PLANS if target == "paper" else tuple(target.split("+"))
            aimed = check_plan([load_profile(name, search) for name in names], station, noise)
            goal = ("+".join(names), aimed)
    for triad, design in check.triads.items():
        if design is None:
            console.print(f"{triad}: not calibrated by this plan (no rows)")
            continue
        console.print(
            f"{triad}: {design.rows} windows, rank {design.rank}, condition {design.condition:.2f}"
        )
        if design.sigma:
            console.print(sigma_table(triad, design.sigma, design.samples_sigma))
    drift = "modelled" if station.solver.bias_drift else "not modelled"
    minutes = f"{check.total_time_s / 60:.1f} min ({check.dwell_s / 60:.1f} min dwell)"
    console.print(f"total run time {minutes}; bias drift {drift}")
    missed = False
    if goal is not None:
        name, aimed = goal
        console.print(f"target {name} (window means), {aimed.total_time_s / 60:.1f} min:")
        for each in SOLVER_MODES:
            verdict = compare(check, aimed, each)
            missed |= each == station.solver.mode and not verdict.reached
            console.print("  " + verdict_line(verdict), highlight=False, soft_wrap=True)
    for problem in check.errors:
        err_console.print(f"[red]rejected:[/red] {escape(problem)}", highlight=False)
    if check.errors or missed:
        raise typer.Exit(FAILED)


def search_path(config: Path | None) -> SearchPath:
    """The search path of the station file, or of the environment and the shipped folders."""
    return SearchPath.of(load_station(config) if config else None)


@profile_app.command("list")
def profile_list(config: ConfigOption = None) -> None:
    """Every profile name on the search path, with its file and where that came from."""
    with exit_codes():
        search = search_path(config)
    for line in listing_lines(search.profiles(), search.profile_folders):
        console.print(line, highlight=False, markup=False, soft_wrap=True)


@parts_app.command("list")
def parts_list(config: ConfigOption = None) -> None:
    """Every part number with a limits file on the search path, with its file and origin."""
    with exit_codes():
        search = search_path(config)
    for line in listing_lines(search.parts(), search.part_folders):
        console.print(line, highlight=False, markup=False, soft_wrap=True)
