"""Memory of a long many-slot run's sample path (prints figures; not a test).

Feeds 16 slots x 400 Hz of synthetic IMU blocks (40 samples each, as a reader
delivers them) for one hour of sample time through what a run does with them:
each slot's ``SlotStream`` (windows of 60 s are cut from it and released, as the
sequencer does) and the run's ``RawWriter`` (appended per block, synced per
window). Prints the resident set size every ten minutes of sample time, the
raw file's size, and the time per hour of data; the RSS must stay flat.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from turncal.drivers.imu import SampleBlock
from turncal.service.station.raw_file import RawWriter
from turncal.service.station.streams import SlotStream

RATE_HZ = 400.0
BLOCK = 40
WINDOW_S = 60.0


def rss_mb() -> float:
    """Resident set size now (MB), from /proc (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--slots", type=int, default=16)
    parser.add_argument("--hours", type=float, default=1.0)
    arguments = parser.parse_args()
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((BLOCK, 3))
    streams = {slot: SlotStream() for slot in range(1, arguments.slots + 1)}
    blocks_total = int(arguments.hours * 3600 * RATE_HZ / BLOCK)
    per_window = int(WINDOW_S * RATE_HZ / BLOCK)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        writer = RawWriter(Path(folder) / "run-1.raw")
        print(f"{arguments.slots} slots at {RATE_HZ:g} Hz, {arguments.hours:g} h of samples")
        print(f"  start: RSS {rss_mb():7.1f} MB")
        for index in range(blocks_total):
            counter = np.arange(index * BLOCK, (index + 1) * BLOCK, dtype=np.int64)
            sample_time = counter / RATE_HZ
            for slot, stream in streams.items():
                block = SampleBlock(
                    counter=counter,
                    sample_time_s=sample_time,
                    host_time_s=sample_time + 0.002,
                    specific_force=noise + slot,
                    angular_rate=noise,
                    temperature_c=np.full(BLOCK, 25.0),
                )
                stream.add(block)
                writer.append(slot, block)
            if (index + 1) % per_window == 0:  # a window ends: cut it, sync, release
                end = float(sample_time[-1])
                for stream in streams.values():
                    stream.window(end - WINDOW_S, end)
                    stream.release_before(end - WINDOW_S)
                writer.sync()
            if (index + 1) % (10 * per_window) == 0:
                minutes = (index + 1) * BLOCK / RATE_HZ / 60
                size = writer.path.stat().st_size / 1e6
                print(f"  {minutes:5.0f} min: RSS {rss_mb():7.1f} MB, raw file {size:8.1f} MB")
        writer.close()
        elapsed = time.perf_counter() - started
        size = writer.path.stat().st_size / 1e6
        print(f"  wrote {size:.0f} MB in {elapsed:.1f} s ({elapsed / arguments.hours:.1f} s per h)")


if __name__ == "__main__":
    main()
