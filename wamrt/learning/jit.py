"""Whether this process compiles the learners' loops with numba, and the one way they are compiled.

numba is used where it can run: it is installed, ``WAMRT_NO_JIT`` is unset (or 0), and the process may create
executable memory. A process confined by systemd's ``MemoryDenyWriteExecute=`` (the deployed units), or by a
seccomp filter like it, may not: numba's code generator would be killed there, so the learners take their
numpy reference paths instead (slower, the same numbers to rounding; docs/learning.md §10). The check maps one
page writable and executable, which such a filter refuses.
"""

from __future__ import annotations

import functools
import logging
import mmap
import os
from collections.abc import Callable
from typing import Any

log = logging.getLogger("wamrt.learning")


def executable_memory_allowed() -> bool:
    """True if this process may map memory both writable and executable (no MemoryDenyWriteExecute=)."""
    try:
        page = mmap.mmap(-1, mmap.PAGESIZE, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
    except (OSError, ValueError):
        return False
    page.close()
    return True


@functools.cache
def numba_module() -> Any:
    """The numba module, or None where compiling is off, forbidden or impossible (logged once, with why)."""
    if os.environ.get("WAMRT_NO_JIT", "") not in ("", "0"):
        log.info("WAMRT_NO_JIT is set: the learners run their numpy paths")
        return None
    if not executable_memory_allowed():
        log.info("this process may not create executable memory (MemoryDenyWriteExecute=): numpy paths")
        return None
    try:
        import numba
    except ImportError:
        log.info("numba is not installed: the learners run their numpy paths")
        return None
    return numba


def njit(fn: Callable[..., Any]) -> Any:
    """*fn* compiled by numba (nopython, no GIL, cached on disk beside its module), or None (:func:`numba_module`)."""
    numba = numba_module()
    return None if numba is None else numba.njit(cache=True, nogil=True)(fn)
