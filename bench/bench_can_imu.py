"""Benchmark of the CAN IMU decode and encode paths (prints figures; not a test).

Encodes random samples with the simulator's encoder (Accel, Gyro, Time frames per
sample), then feeds the frames to a fresh ``FrameAssembler`` the way the driver's
reader thread does and takes them as arrays; prints the median, over the repeats,
of frames per second on one core for the assembler (decode + assembly + take) and
for the encoder. Bus transport (python-can, socketcand) is not included.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from turncal.drivers.imu.base import SampleBlock
from turncal.drivers.imu.can_imu import FrameAssembler, load_imu_dbc
from turncal.drivers.sim.bench import SimBench
from turncal.drivers.sim.can_imu_server import CanImuSimulator
from turncal.drivers.sim.imu_model import ImuTruth, Site

NODE = 0


def random_block(samples: int, seed: int = 1) -> SampleBlock:
    """``samples`` consecutive samples at 100 Hz with random sensor values."""
    rng = np.random.default_rng(seed)
    counter = np.arange(samples, dtype=np.int64)
    return SampleBlock(
        counter=counter,
        sample_time_s=counter / 100.0,
        host_time_s=np.zeros(samples),
        specific_force=rng.normal(0.0, 9.8, (samples, 3)),
        angular_rate=rng.normal(0.0, 1.0, (samples, 3)),
        temperature_c=rng.normal(35.0, 1.0, samples),
    )


def simulator() -> CanImuSimulator:
    """A simulator used only for its encoder (no link is started)."""
    bench = SimBench(
        Site(latitude_deg=45.0, gravity_m_s2=9.80620), imus={1: ImuTruth.random(1, "00000001")}
    )
    return CanImuSimulator(bench.imu(1), NODE, lambda frame_id, data: None)


def decode_rate(frames: list[tuple[int, bytes]]) -> float:
    """Frames per second through feed (one call per frame) and one take."""
    assembler = FrameAssembler(load_imu_dbc(), NODE)
    feed = assembler.feed
    started = time.perf_counter()
    for frame_id, data in frames:
        feed(frame_id, data, 0.0)
    taken = assembler.take()
    elapsed = time.perf_counter() - started
    if 3 * len(taken.counter) != len(frames):
        raise SystemExit(f"assembled {len(taken.counter)} samples from {len(frames)} frames")
    return len(frames) / elapsed


def encode_rate(sim: CanImuSimulator, block: SampleBlock) -> float:
    """Frames per second out of the simulator's encoder."""
    started = time.perf_counter()
    frames = sim.encode(block)
    return len(frames) / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=50_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    sim = simulator()
    block = random_block(args.samples)
    frames = sim.encode(block)
    decode = [decode_rate(frames) for _ in range(args.repeat)]
    encode = [encode_rate(sim, block) for _ in range(args.repeat)]
    for name, rates in (("driver decode+assembly", decode), ("simulator encode", encode)):
        print(
            f"{name}: {len(frames)} frames, median {statistics.median(rates):,.0f} frames/s"
            f" (min {min(rates):,.0f}, max {max(rates):,.0f}, {args.repeat} repeats)"
        )


if __name__ == "__main__":
    main()
