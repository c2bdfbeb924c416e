"""The C heap of the long-lived service process: freed memory given back to the system.

A run allocates and frees many buffers of up to a megabyte (sample blocks, window
slices, the solver's work arrays). glibc's malloc keeps such freed memory in the
heap, in holes between small live allocations, so the resident size of ``turncal
serve`` grew by about 3 MB per run while Python's own heap stayed flat
(tracemalloc). ``malloc_trim`` returns the free pages after each run.
"""

from __future__ import annotations

import ctypes
import sys


def trim_heap() -> None:
    """Give the C heap's free pages back to the system (glibc ``malloc_trim(0)``; on other
    C libraries nothing)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    trim(0)
