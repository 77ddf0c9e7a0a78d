"""``wamrt bench loop``: the driver's 500 Hz loop in real time, against the emulated arm.

Start-up as on a real arm, Shift-activate on the emulated pendant, then the loop holds the arm for the
given time (60 s by default) while this process does nothing else. Two set-ups: the emulator in this
process over python-can ``virtual`` (its clock thread and the loop share the GIL), and ``wamrt emulate``
(MuJoCo plant) in its own process over the socketcand server on 127.0.0.1.

Figures: period p50/p99/max, p99 of |period − 2 ms|, overrun fraction, GET-P-to-last-reply latency,
missed-reply cycles and the CPU share of the loop thread; each set-up once at normal priority and, where
the process may, once with the loop thread under SCHED_FIFO (priority 80, the driver's ``fifo_priority``).
Targets (issue 5): p99 period error ≤ 0.5 ms and
overruns ≤ 0.1 % in-process; ≤ 1 ms and ≤ 1 % across processes.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import platform
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from typing import Any

import can

from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.link import BusLink
from wamrt.drivers.wam.controller import ArmController
from wamrt.drivers.wam.loop import ControlLoop, LoopStats
from wamrt.drivers.wam.puckbus import PuckBus
from wamrt.drivers.wam.startup import StartupConfig, start_up
from wamrt.errors import WamrtError

from .common import version_of, write_json
from .emulator import emulator_process

Pendant = Callable[[str], None]
FIFO_PRIORITY = 80
TARGETS = {"in_process": (0.5, 0.001), "across_processes": (1.0, 0.01)}  # p99 period error ms, overruns


@contextlib.contextmanager
def in_process() -> Iterator[tuple[can.BusABC, Pendant]]:
    channel = f"bench-loop-{os.getpid()}"
    arm_bus = can.Bus(interface="virtual", channel=channel)
    host = can.Bus(interface="virtual", channel=channel)
    link = BusLink(EmulatedArm(), arm_bus)
    try:
        yield host, link.arm.pendant
    finally:
        link.close()
        host.shutdown()
        arm_bus.shutdown()


def _zenoh_pendant(endpoint: str, rig: str = "lab") -> Pendant:
    from wamrt import keys
    from wamrt.bus import Bus
    from wamrt.config import ZenohConfig
    from wamrt.messages import PendantCommand, SafetyStatus
    from wamrt.session import tool_config

    def press(action: str) -> None:
        async def go() -> list[Any]:
            async with await Bus.open(tool_config(ZenohConfig(connect=[endpoint]))) as bus:
                key = keys.arm(rig, "arm1", "pendant")
                return await bus.get(key, SafetyStatus, payload=PendantCommand(action=action), timeout=5.0)

        if not asyncio.run(go()):
            raise WamrtError(f"the emulated pendant at {endpoint} did not answer")

    return press


@contextlib.contextmanager
def across_processes() -> Iterator[tuple[can.BusABC, Pendant]]:
    with emulator_process() as (bus, endpoint):
        yield bus, _zenoh_pendant(endpoint)


def run_loop(bus: can.BusABC, pendant: Pendant, seconds: float, spin: float, fifo: int | None) -> dict[str, Any]:
    pb = PuckBus(bus, "bench")
    info = start_up(pb, StartupConfig(wake_settle_s=0.2, enumerate_window_s=0.005), lambda text: None)
    loop = ControlLoop(pb, info, ArmController(info.model), spin=spin, fifo_priority=fifo)
    window = int(seconds * 500) + 1000
    loop.stats = LoopStats(nominal=loop.period, periods=deque(maxlen=window), latencies=deque(maxlen=window))
    loop.start()
    try:
        pendant("activate")
        done = threading.Event()
        done.wait(seconds)  # this thread idles; the loop runs in its own
        if loop.safety.name != "ACTIVE":
            raise WamrtError(f"the arm was not active at the end of the run ({loop.safety.name})")
    finally:
        loop.stop()
    if loop.fault:
        raise WamrtError(f"the loop faulted during the benchmark: {loop.fault}")
    return {**loop.stats.summary(), "safety": loop.safety.name}


def fifo_permitted(priority: int = FIFO_PRIORITY) -> bool:
    """Whether this process may put a thread under SCHED_FIFO (root, or CAP_SYS_NICE / RLIMIT_RTPRIO)."""
    result: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            result.append(True)
        except (PermissionError, OSError, AttributeError):
            result.append(False)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return result[0]


def run(seconds: float, spin_across: float = 0.0003) -> dict[str, Any]:
    results: dict[str, Any] = {}
    setups = [("in_process", in_process, 0.0, None), ("across_processes", across_processes, spin_across, None)]
    if fifo_permitted():
        setups += [("in_process_fifo", in_process, 0.0, FIFO_PRIORITY),
                   ("across_processes_fifo", across_processes, spin_across, FIFO_PRIORITY)]  # fmt: skip
    for name, setup, spin, fifo in setups:
        with setup() as (bus, pendant):
            r = run_loop(bus, pendant, seconds, spin, fifo)
        r["fifo_priority"] = fifo
        err_ms, overruns = TARGETS[name.removesuffix("_fifo")]
        r["targets"] = {"period_error_p99_ms_at_most": err_ms, "overrun_fraction_at_most": overruns,
                        "met": r["period_error_p99_ms"] <= err_ms and r["overrun_fraction"] <= overruns}
        results[name] = r
        print(
            f"  {name:<21} period p50 {r['period_p50_ms']:.3f} p99 {r['period_p99_ms']:.3f} max "
            f"{r['period_max_ms']:.2f} ms | |err| p99 {r['period_error_p99_ms']:.3f} ms | overruns "
            f"{100 * r['overrun_fraction']:.3f} % | GET P→last reply p50 {r['latency_p50_ms']:.3f} p99 "
            f"{r['latency_p99_ms']:.3f} ms | missed {r['missed_cycles']} | loop CPU {100 * r['cpu_share']:.0f} %"
            f" | targets {'met' if r['targets']['met'] else 'MISSED'}",
            flush=True,
        )  # fmt: skip
    return {
        "benchmark": "loop",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": {"python": platform.python_version(), "python_can": version_of("python-can"),
                 "wamrt": version_of("wamrt"), "cpus": os.cpu_count(), "platform": platform.platform(),
                 "switch_interval_s": sys.getswitchinterval()},
        "params": {"seconds": seconds, "period_ms": 2.0, "spin_across_ms": spin_across * 1e3},
        **results,
    }  # fmt: skip


def main(count: int = 0, seconds: float = 60.0, out: str = "bench/results/loop.json") -> int:
    if seconds <= 0:
        raise WamrtError("bench loop needs seconds > 0")
    print(f"wamrt bench loop: {seconds:g} s of the 500 Hz loop holding the emulated arm, in-process and across")
    doc = run(seconds)
    print(f"wrote {write_json(doc, out)}")
    return 0
