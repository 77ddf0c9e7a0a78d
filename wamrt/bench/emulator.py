"""``wamrt bench emulator``: how fast the emulated arm answers, in one process and across processes.

- GET→reply latency: GET STAT to puck 1, time until its reply (ID 0x426) arrives, one at a time; over a
  python-can ``virtual`` bus in this process, and through ``wamrt emulate``'s socketcand server from
  another process (python-can's ``socketcand`` client, TCP on 127.0.0.1).
- Complete 7-DOF cycles per second: GET P to group 4, the seven packed replies, the two packed-torque
  frames (the driver's 2 ms cycle, back to back, as fast as they go).

Targets (issue 3): p99 < 1 ms in-process, < 2 ms across processes (libbarrett's 1 ms enumeration
window), and >= 1,000 complete cycles/s in-process.
"""

from __future__ import annotations

import contextlib
import os
import platform
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import can

from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.link import BusLink
from wamrt.errors import WamrtError
from wamrt.session import free_loopback_port

from .common import percentiles, version_of, write_json

_perf = time.perf_counter_ns
GET_STAT = bytes([5])
GET_P = bytes([48])
ZERO_TORQUES = bytes([0xAA, 0, 0, 0, 0, 0, 0, 0])


def _recv_id(bus: can.BusABC, can_id: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None and msg.arbitration_id == can_id:
            return True
    return False


def _send(bus: can.BusABC, can_id: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def get_latencies(bus: can.BusABC, count: int, warmup: int = 200) -> tuple[list[float], int]:
    """*count* GET STAT → reply round trips to puck 1, in µs, and how many got no reply within 0.1 s."""
    out: list[float] = []
    lost = 0
    for i in range(warmup + count):
        t0 = _perf()
        _send(bus, 0x001, GET_STAT)
        ok = _recv_id(bus, 0x426, 0.1)
        if i >= warmup:
            if ok:
                out.append((_perf() - t0) / 1000.0)
            else:
                lost += 1
    return out, lost


def wake_all(bus: can.BusABC, dof: int = 7, timeout: float = 5.0) -> None:
    """SET STAT=2 to every puck, then GET STAT until each answers 2 (§10 step 5)."""
    for n in range(1, dof + 1):
        _send(bus, n, bytes([0x85, 0, 2, 0, 0, 0]))
        time.sleep(0.01)
    deadline = time.monotonic() + timeout
    for n in range(1, dof + 1):
        while True:
            _send(bus, n, GET_STAT)
            msg = bus.recv(0.05)
            if msg is not None and msg.arbitration_id == (0x406 | n << 5) and bytes(msg.data)[2] == 2:
                break
            if time.monotonic() > deadline:
                raise WamrtError(f"puck {n} did not wake")


def cycles_per_second(bus: can.BusABC, seconds: float, dof: int = 7) -> dict[str, float]:
    """Complete cycles (request, all replies, torque frames) run back to back for *seconds*."""
    replies = {0x403 | n << 5 for n in range(1, dof + 1)}
    done = incomplete = 0
    t0 = time.perf_counter()
    end = t0 + seconds
    while time.perf_counter() < end:
        _send(bus, 0x404, GET_P)
        pending = set(replies)
        deadline = time.monotonic() + 0.05
        while pending and (left := deadline - time.monotonic()) > 0:
            msg = bus.recv(left)
            if msg is not None:
                pending.discard(msg.arbitration_id)
        if pending:
            incomplete += 1
        else:
            done += 1
        _send(bus, 0x401, ZERO_TORQUES)
        _send(bus, 0x402, ZERO_TORQUES)
    elapsed = time.perf_counter() - t0
    return {"cycles": done, "incomplete": incomplete, "seconds": elapsed, "cycles_per_s": done / elapsed}


@contextlib.contextmanager
def in_process() -> Iterator[can.BusABC]:
    channel = f"bench-emulator-{os.getpid()}"
    arm_bus = can.Bus(interface="virtual", channel=channel)
    host = can.Bus(interface="virtual", channel=channel)
    link = BusLink(EmulatedArm(), arm_bus)
    try:
        yield host
    finally:
        link.close()
        host.shutdown()
        arm_bus.shutdown()


@contextlib.contextmanager
def across_processes() -> Iterator[can.BusABC]:
    """``wamrt emulate`` in a child process; this process connects with python-can's socketcand client."""
    with emulator_process() as (bus, _endpoint):
        yield bus


@contextlib.contextmanager
def emulator_process(*args: str) -> Iterator[tuple[can.BusABC, str]]:
    """``wamrt emulate *args`` in a child process: a socketcand client bus to it and its zenoh endpoint."""
    can_port, zenoh_port = free_loopback_port(), free_loopback_port()
    child = subprocess.Popen(
        [sys.executable, "-m", "wamrt", "emulate", "--port", str(can_port), "--listen",
         f"tcp/127.0.0.1:{zenoh_port}", "--connect", f"tcp/127.0.0.1:{zenoh_port}", *args],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    bus = None
    try:
        deadline = time.monotonic() + 20
        while True:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", can_port), 0.2):
                break
            if child.poll() is not None or time.monotonic() > deadline:
                err = child.stderr.read().decode() if child.stderr else ""
                raise WamrtError(f"wamrt emulate did not start: {err.strip()[-500:]}")
            time.sleep(0.05)
        bus = can.Bus(interface="socketcand", channel="can0", host="127.0.0.1", port=can_port, tcp_tune=True)
        yield bus, f"tcp/127.0.0.1:{zenoh_port}"
    finally:
        if bus is not None:
            bus.shutdown()
        child.send_signal(signal.SIGTERM)
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(5)


def run(count: int, seconds: float) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for name, setup in (("in_process", in_process), ("across_processes", across_processes)):
        with setup() as bus:
            samples, lost = get_latencies(bus, count)
            wake_all(bus)
            cycles = cycles_per_second(bus, seconds)
        results[name] = {"get_reply_us": {**percentiles(samples), "lost": lost}, "cycles": cycles}
        fig = results[name]["get_reply_us"]
        print(
            f"  {name:<17} GET→reply p50 {fig['p50']:7.1f} µs  p99 {fig['p99']:7.1f} µs"
            f"  max {fig['max']:8.1f} µs  lost {lost}"
            f"   complete 7-DOF cycles {cycles['cycles_per_s']:8,.0f}/s",
            flush=True,
        )
    inp, xp = results["in_process"], results["across_processes"]
    return {
        "benchmark": "emulator",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": {"python": platform.python_version(), "python_can": version_of("python-can"),
                 "wamrt": version_of("wamrt"), "cpus": os.cpu_count(), "platform": platform.platform()},
        "params": {"count": count, "cycle_seconds": seconds, "model": "wam7w"},
        **results,
        "targets": {
            "in_process_p99_below_us": 1000, "across_processes_p99_below_us": 2000,
            "in_process_cycles_per_s_at_least": 1000,
            "in_process_p99_met": inp["get_reply_us"]["p99"] < 1000,
            "across_processes_p99_met": xp["get_reply_us"]["p99"] < 2000,
            "in_process_cycles_met": inp["cycles"]["cycles_per_s"] >= 1000,
        },
    }  # fmt: skip


def main(count: int = 5000, seconds: float = 3.0, out: str = "bench/results/emulator.json") -> int:
    if count < 1 or seconds <= 0:
        raise WamrtError("bench emulator needs count >= 1 and seconds > 0")
    print("wamrt bench emulator: GET→reply latency and complete 7-DOF cycles, in-process and across processes")
    doc = run(count, seconds)
    t = doc["targets"]
    print(
        f"  targets: in-process p99 < 1 ms {'met' if t['in_process_p99_met'] else 'MISSED'};"
        f" across processes p99 < 2 ms {'met' if t['across_processes_p99_met'] else 'MISSED'};"
        f" >= 1,000 cycles/s in-process {'met' if t['in_process_cycles_met'] else 'MISSED'}"
    )
    print(f"wrote {write_json(doc, out)}")
    return 0
