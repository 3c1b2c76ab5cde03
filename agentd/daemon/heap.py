"""Giving the C heap's free pages back to the kernel after the daemon's few large one-off computations.

Building a ``Problem`` (every leg of the mission: shapely geometries, numpy
temporaries, path tuples) and a patrol plan (PyVRP's model of every edge, in a
worker thread) allocate and free tens of megabytes of small blocks. glibc keeps
freed blocks in its arenas for reuse and returns only the top of the main heap
on its own, so the daemon's resident memory stayed at its peak: with the
200-target mission, 16 MB of it free inside malloc's arenas
(bench/bench_memory.py). ``malloc_trim(0)`` hands the free pages of every arena
back (``madvise(MADV_DONTNEED)``); it takes about a millisecond and changes no
data, so it runs after each of those computations and nowhere else.

Where the C library is not glibc (musl, macOS) there is nothing to call and
:func:`release` does nothing.
"""

from __future__ import annotations

import ctypes

try:  # the symbols the process already has: glibc's malloc_trim, if the C library is glibc
    _malloc_trim = ctypes.CDLL(None).malloc_trim
    _malloc_trim.argtypes = [ctypes.c_size_t]
    _malloc_trim.restype = ctypes.c_int
except (OSError, AttributeError):
    _malloc_trim = None


def release() -> bool:
    """Return malloc's free pages to the kernel (``malloc_trim(0)``); False where the C library cannot.

    Thread-safe (glibc locks each arena while it trims it), and it releases the
    GIL while it runs (a ``ctypes.CDLL`` call), so it may run on any thread.
    """
    if _malloc_trim is None:
        return False
    _malloc_trim(0)
    return True
