"""The heap of the long-lived service process: a run's memory given back after it.

Two things kept a finished run's memory in ``turncal serve``:

- garbage in reference cycles, left for Python's rare oldest-generation
  collection: resident memory rose for six or seven runs, then fell back by
  35 MB, a sawtooth of +22 % at its peak (which objects form the cycles is not
  traced);
- glibc's malloc, which keeps freed buffers of up to a megabyte in the heap, in
  holes between small live allocations.

``trim_heap`` collects the cycles, then returns the free pages (``malloc_trim``).
With both, ten runs back to back stayed within 3 % of the first
(``bench/bench_soak.py``).
"""

from __future__ import annotations

import ctypes
import gc
import sys


def trim_heap() -> None:
    """Collect reference cycles, then give the C heap's free pages back to the system
    (glibc ``malloc_trim(0)``; on other C libraries only the collection)."""
    gc.collect()
    if not sys.platform.startswith("linux"):
        return
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    trim(0)
