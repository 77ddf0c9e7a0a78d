"""wamrt.learning.heap: with freed memory kept, AL-sized arrays allocated again do not page-fault."""

from __future__ import annotations

import subprocess
import sys

import pytest

PROBE = """
import resource, sys
import numpy as np
from wamrt.learning import heap
if sys.argv[1] == "tuned":
    assert heap.keep_freed_memory()
    assert heap.keep_freed_memory()  # once per process; a second call is harmless
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
def round_trip():  # four 4 MiB arrays written and freed together, like one AL update's temporaries
    arrays = [np.ones(1 << 19) for _ in range(4)]
    del arrays
round_trip()
before = faults()
for _ in range(10):
    round_trip()
print(faults() - before)
"""


def faults_of(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, timeout=60, check=True)
    return int(out.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt and its page-fault counts")
def test_kept_memory_does_not_fault_again():
    untuned, tuned = faults_of("default"), faults_of("tuned")
    assert untuned > 10_000  # glibc gives the 16 MiB back each time: a fault per page (4 × 1024 per round)
    assert tuned < 500
