"""Keep freed memory in the process for the batch learners (glibc's malloc), so big arrays do not page-fault.

AL allocates arrays of several MB per update (the normals, the rollouts, the weighted deviations: 3.3 MB each
for 16 dual-arm simulations of 1000 rollouts). glibc serves such blocks by ``mmap`` and unmaps them when they
are freed, so each new one costs a page fault per 4 KiB page, about 160 000 in one such AL row, some 8 % of
its time on the development machine. :func:`keep_freed_memory` raises the mmap threshold and the trim
threshold (``mallopt``), so these blocks come from the heap and stay mapped once touched. The price is that
the process keeps its peak heap until it exits: right for the experiment workers and benchmarks, which call
it; the daemon does not. Where the C library is not glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import logging

log = logging.getLogger("wamrt.learning")

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD_BYTES = 256 * 2**20  # blocks below this come from the heap (glibc's maximum is 32 MiB by default)
TRIM_THRESHOLD_BYTES = 1024 * 2**20  # free memory kept at the top of the heap before it is given back


@functools.cache
def keep_freed_memory() -> bool:
    """Tune glibc's malloc as the module docstring says (once per process); True where it took effect."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        log.debug("no mallopt in this C library: malloc left as it is")
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
