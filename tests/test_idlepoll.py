"""``wamrt idle-poll``: SCHED_IDLE spinners on the chosen cores while it runs, none after."""

from __future__ import annotations

import os

import pytest

from wamrt import idlepoll
from wamrt.errors import WamrtError


def _policy(pid: int) -> int:
    return os.sched_getscheduler(pid)


def _affinity(pid: int) -> set[int]:
    return os.sched_getaffinity(pid)


def test_a_spinner_per_core_at_sched_idle_and_none_after() -> None:
    cores = os.sched_getaffinity(0)
    with idlepoll.keep_cores_awake() as pids:
        assert len(pids) == len(cores)
        for pid in pids:  # each child said it was set up before keep_cores_awake returned
            assert _policy(pid) == os.SCHED_IDLE
        assert {next(iter(_affinity(pid))) for pid in pids} == cores
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # stopped and reaped


def test_cpu_lists_are_checked() -> None:
    assert idlepoll.parse_cpus(None) is None
    first = min(os.sched_getaffinity(0))
    assert idlepoll.parse_cpus(str(first)) == {first}
    with pytest.raises(WamrtError, match="expected core numbers"):
        idlepoll.parse_cpus("zero")
    with pytest.raises(WamrtError, match="may use cores"):
        idlepoll.parse_cpus("4095")
