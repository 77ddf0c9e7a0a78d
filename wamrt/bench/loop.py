"""``wamrt bench loop``: the driver's 500 Hz loop in real time, against the emulated arm.

Start-up as on a real arm, Shift-activate on the emulated pendant, then the loop holds the arm for the
given time (60 s by default) while this process does nothing else. Two set-ups: the emulated arm in this
process on an in-process :class:`~wamrt.backends.can.hub.CanHub` (its clock thread and the loop share the
GIL), and ``wamrt emulate`` (MuJoCo plant) in its own process over the socketcand server on 127.0.0.1.

Options (``wamrt bench loop --help``): ``--stress cpu`` runs one busy process per core beside it for the
whole run; ``--cpus N`` pins this process, the emulator and the hogs to the first N cores; ``--wire strict``
makes the emulated bus deliver every frame at its 1 Mbit/s transmit-complete time, as a real arm's bus
does; ``--fifo PRIO`` puts the loop (and the emulator's threads) under SCHED_FIFO where permitted;
``--setup`` picks one set-up.

Figures: the period the loop chose (its governor may lengthen it on a host that cannot hold 2 ms), period
p50/p99/max and the p99 of |period − nominal|, overruns, missed-reply cycles, late replies, GET P → last
reply latency, the loop thread's CPU per cycle and its share of a core, and each phase of a cycle (drain,
request, wait for the replies, decode, control, send) in wall time and CPU. Goals across
processes, in every stress mode: period error p99 ≤ 1 ms, overruns ≤ 1 %, no fault; the cycle's own CPU
(everything but waiting) ≤ 150 µs p50.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import can

from wamrt.backends.can.hub import CanHub
from wamrt.backends.can.hubbus import HubBus
from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.link import HubLink
from wamrt.backends.emulator.mujoco_model import single_arm_scene
from wamrt.backends.emulator.mujoco_plant import MujocoScene
from wamrt.drivers.wam.controller import ArmController
from wamrt.drivers.wam.loop import PHASES, ControlLoop, LoopStats
from wamrt.drivers.wam.options import StartupOptions
from wamrt.drivers.wam.puckbus import PuckBus
from wamrt.drivers.wam.startup import StartupConfig, start_up
from wamrt.errors import WamrtError
from wamrt.messages import PendantAction, PendantCommand, SafetyStatus
from wamrt.progress import Progress

from .common import host_line, host_record, write_json
from .emulator import emulator_process, process_cpu_seconds
from .stress import stressed

Pendant = Callable[[PendantAction], None]
FIFO_PRIORITY = 80  # the driver's fifo_priority in deploy/wamrt.toml (the emulator's threads get it too)
SETUPS = ("in_process", "across_processes")
GOALS = {"period_error_p99_ms": 1.0, "overrun_fraction": 0.01, "own_cpu_p50_us": 150.0}


@contextlib.contextmanager
def in_process(wire: str = "loose", fifo: int | None = None) -> Iterator[tuple[can.BusABC, Pendant]]:
    """The emulated arm (MuJoCo, single-arm scene) on a hub of this process; the host's bus joins it."""
    hub = CanHub("bench-loop", limit=wire == "strict", slack=0.0)
    scene = MujocoScene(single_arm_scene())
    link = HubLink(EmulatedArm("wam7w", scene.arms["arm1"]), hub, fifo_priority=fifo)
    host = HubBus(hub=hub)
    loop_thread: threading.Thread | None = None
    if wire == "strict":  # held-back frames are delivered from an event loop: give the hub one
        ready, stop = threading.Event(), threading.Event()

        def serve() -> None:
            async def run() -> None:
                hub.bind()
                ready.set()
                while not stop.is_set():
                    await asyncio.sleep(0.05)
                hub.unbind()

            asyncio.run(run())

        loop_thread = threading.Thread(target=serve, name="bench-hub-loop", daemon=True)
        loop_thread.start()
        ready.wait(5)
    try:
        yield host, link.arm.pendant
    finally:
        if loop_thread is not None:
            stop.set()
            loop_thread.join(5)
        link.close()
        host.shutdown()


@dataclass
class _ZenohPendant:
    """The pendant of an emulator process, pressed through its zenoh queryable."""

    endpoint: str
    rig: str = "lab"
    pid: int | None = None  # the emulator process: its CPU is measured too (run_loop)

    def __call__(self, action: PendantAction) -> None:
        from wamrt import keys
        from wamrt.bus import Bus
        from wamrt.config import ZenohConfig
        from wamrt.session import tool_config

        async def go() -> list[Any]:
            async with await Bus.open(tool_config(ZenohConfig(connect=[self.endpoint]))) as bus:
                key = keys.arm(self.rig, "arm1", "pendant")
                return await bus.get(key, SafetyStatus, payload=PendantCommand(action=action), timeout=5.0)

        if not asyncio.run(go()):
            raise WamrtError(f"the emulated pendant at {self.endpoint} did not answer")


@contextlib.contextmanager
def across_processes(wire: str = "loose", fifo: int | None = None) -> Iterator[tuple[can.BusABC, Pendant]]:
    args = ["--wire", wire] + (["--fifo", str(fifo)] if fifo else [])
    with emulator_process(*args) as emu:
        yield emu.bus, _ZenohPendant(emu.endpoint, pid=emu.pid)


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


def run_loop(
    bus: can.BusABC,
    pendant: Pendant,
    seconds: float,
    spin: float,
    fifo: int | None,
    adaptive: bool = True,
) -> dict[str, Any]:
    """Start-up, activate, hold for *seconds*; the loop's figures, its timing verdicts and any fault."""
    pb = PuckBus(bus, "bench")
    info = start_up(pb, StartupConfig(StartupOptions(wake_settle_s=0.2), enumerate_window_s=0.005), lambda text: None)
    events: list[str] = []
    loop = ControlLoop(
        pb,
        info,
        ArmController(info.model),
        spin=spin,
        fifo_priority=fifo,
        adaptive=adaptive,
        profile=True,
        on_event=lambda kind, text: events.append(f"{kind}: {text}"),
    )
    loop.stats = LoopStats(nominal=loop.period, window=int(seconds * 500) + 1000)
    emulator_pid = getattr(pendant, "pid", None)
    loop.start()
    try:
        pendant("activate")
        emu0, wall0 = (process_cpu_seconds(emulator_pid) if emulator_pid else 0.0), time.monotonic()
        bar = Progress(math.ceil(seconds), "holding the arm", "s", every_s=10.0)
        end, pause = wall0 + seconds, threading.Event()
        while (left := end - time.monotonic()) > 0:  # this thread idles (a wake a second); the loop runs in its own
            pause.wait(min(1.0, left))
            bar.step()
        bar.done()
        safety = loop.safety.name
        emu_share = ((process_cpu_seconds(emulator_pid) - emu0) / (time.monotonic() - wall0)) if emulator_pid else None
    finally:
        loop.stop()
    r: dict[str, Any] = {
        **loop.stats.summary(),
        "safety": safety,
        "fault": loop.fault,
        "refusal": loop.refusal,
        "final_period_ms": loop.period * 1e3,
        "reply_window_ms": loop.reply_window * 1e3,
        "realtime": loop.realtime,
        "timing": loop.timing.reason,
        "events": events,
        "emulator_cpu_share": emu_share,
    }
    own = [r[f"{p}_cpu_p50_us"] for p in PHASES if p != "wait" and f"{p}_cpu_p50_us" in r]
    r["own_cpu_p50_us"] = sum(own)  # the cycle's CPU without waiting for the replies (p50 of each phase)
    return r


def _line(name: str, r: dict[str, Any]) -> str:
    phases = " ".join(f"{p} {r.get(f'{p}_p50_us', 0):.0f}/{r.get(f'{p}_cpu_p50_us', 0):.0f}" for p in PHASES)
    share = r.get("emulator_cpu_share")
    emu = f" | emulator process {100 * share:.0f} % of a core" if share is not None else ""
    return (
        f"  {name:<17} period {r['final_period_ms']:.1f} ms | p50 {r['period_p50_ms']:.3f} p99 {r['period_p99_ms']:.3f}"
        f" max {r['period_max_ms']:.1f} ms | |err| p99 {r['period_error_p99_ms']:.3f} ms | overruns"
        f" {100 * r['overrun_fraction']:.2f} % | missed {r['missed_cycles']} late {r['late_replies']} | GET P→last"
        f" reply p50 {r['latency_p50_ms']:.3f} p99 {r['latency_p99_ms']:.3f} ms | loop CPU {100 * r['cpu_share']:.0f} %"
        f" of a core, own {r['own_cpu_p50_us']:.0f} µs/cycle{emu} | phases p50 wall/CPU µs: {phases}"
        f" | {'FAULT ' + r['fault'] if r['fault'] else 'no fault'} | goals {'met' if r['goals']['met'] else 'MISSED'}"
    )


def run(
    seconds: float,
    *,
    stress: str = "none",
    cpus: int | None = None,
    wire: str = "loose",
    setups: tuple[str, ...] = SETUPS,
    fifo: int | None = None,
    spin_across: float = 0.0003,
    keep_awake: bool = False,
) -> dict[str, Any]:
    results: dict[str, Any] = {}
    with stressed(stress, cpus, keep_awake) as applied:
        host = host_record(**applied, wire=wire, fifo_priority=fifo)
        print(host_line(host), flush=True)
        for name in setups:
            setup = in_process if name == "in_process" else across_processes
            spin = spin_across if name == "across_processes" else 0.0
            with setup(wire, fifo) as (bus, pendant):
                r = run_loop(bus, pendant, seconds, spin, fifo)
            r["goals"] = {**GOALS, "met": r["fault"] is None and all(r[k] <= v for k, v in GOALS.items())}
            results[name] = r
            print(_line(name, r), flush=True)
            for e in r["events"]:
                print(f"      {e}", flush=True)
    return {
        "benchmark": "loop",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": host,
        "params": {
            "seconds": seconds,
            "nominal_period_ms": 2.0,
            "spin_across_ms": spin_across * 1e3,
            "stress": stress,
            "cpus": cpus,
            "wire": wire,
            "fifo": fifo,
            "keep_awake": keep_awake,
        },
        **results,
    }


def main(
    count: int = 0,
    seconds: float = 60.0,
    out: str = "bench/results/loop.json",
    stress: str = "none",
    cpus: int | None = None,
    wire: str = "loose",
    setup: str = "both",
    fifo: int | None = None,
    keep_awake: bool = False,
) -> int:
    if not seconds > 0:
        raise WamrtError("bench loop needs seconds > 0")
    setups = SETUPS if setup == "both" else (setup.replace("-", "_"),)
    if fifo is None:  # as deployed (fifo_priority = 80), where this process may
        fifo = FIFO_PRIORITY if fifo_permitted(FIFO_PRIORITY) else None
    elif fifo == 0:
        fifo = None
    print(
        f"wamrt bench loop: {seconds:g} s of the driver's loop holding the emulated arm ({', '.join(setups)}; "
        f"stress {stress}, cpus {cpus or 'all'}, wire {wire}, SCHED_FIFO {fifo or 'no'}"
        f"{', cores kept awake' if keep_awake else ''})",
        flush=True,
    )
    doc = run(seconds, stress=stress, cpus=cpus, wire=wire, setups=setups, fifo=fifo, keep_awake=keep_awake)
    print(f"wrote {write_json(doc, out)}")
    return 0
