"""Children die with their parent: a SIGKILLed `turncal serve --sim` leaves no simulator."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.system  # whole calibrations, processes or the browser


def children(pid: int) -> set[int]:
    """The process ids of ``pid``'s children (every thread's)."""
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(child) for child in (task / "children").read_text().split()}
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, exited but not yet reaped, does not)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return False
    return fields[0] != "Z"


def test_a_killed_service_leaves_no_simulator_behind(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "turncal.service.cli", "serve", "--sim", "--port", "0"]
    command += ["--db", str(tmp_path / "turncal.sqlite")]
    service = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        assert service.stdout is not None
        ready, _, _ = select.select([service.stdout], [], [], 60.0)
        assert ready and json.loads(service.stdout.readline())["url"]
        simulators = children(service.pid)
        assert len(simulators) == 1, simulators
        (simulator,) = simulators
        assert alive(simulator)
        service.send_signal(signal.SIGKILL)
        service.wait(10)
        deadline = time.monotonic() + 1.0
        while alive(simulator) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not alive(simulator), "the simulator outlived its parent by more than a second"
    finally:
        if service.poll() is None:
            service.kill()
        for pid in children(os.getpid()) - {service.pid}:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
