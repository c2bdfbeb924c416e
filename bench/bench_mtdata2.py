"""Benchmark of the MTData2 parser (prints figures; not a test).

Builds a stream of MTData2 frames in memory (the five XDIs the Xsens driver
configures, 54 bytes each), feeds it to a fresh FrameParser in fixed-size chunks
and prints the median, over the repeats, of frames parsed per second on one core.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from turncal.drivers.imu.mtdata2 import COUNTER_MODULUS, TIME_MODULUS, FrameParser, encode_mtdata2


def build_stream(frames: int, seed: int = 1) -> bytes:
    """``frames`` MTData2 messages with random values and wrapping counters."""
    rng = np.random.default_rng(seed)
    index = np.arange(frames)
    return encode_mtdata2(
        index % COUNTER_MODULUS,
        (index * 25) % TIME_MODULUS,
        rng.normal(25.0, 1.0, frames),
        rng.normal(0.0, 9.8, (frames, 3)),
        rng.normal(0.0, 1.0, (frames, 3)),
    )


def frames_per_second(stream: bytes, frames: int, chunk: int) -> float:
    """Parse ``stream`` fed in ``chunk``-byte pieces; frames parsed per second."""
    parser = FrameParser()
    parsed = 0
    started = time.perf_counter()
    for start in range(0, len(stream), chunk):
        parsed += len(parser.feed(stream[start : start + chunk], 0.0).samples)
    elapsed = time.perf_counter() - started
    if parsed != frames:
        raise SystemExit(f"parsed {parsed} frames of {frames}")
    return parsed / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--chunk", type=int, default=4096, help="bytes per feed")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    stream = build_stream(args.frames)
    rates = [frames_per_second(stream, args.frames, args.chunk) for _ in range(args.repeat)]
    print(
        f"{args.frames} frames ({len(stream) / 1e6:.1f} MB) in {args.chunk}-byte chunks:"
        f" median {statistics.median(rates):,.0f} frames/s"
        f" (min {min(rates):,.0f}, max {max(rates):,.0f}, {args.repeat} repeats)"
    )


if __name__ == "__main__":
    main()
