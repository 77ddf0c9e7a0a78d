"""The WAM driver node against ``wamrt emulate`` in its own process, over the socketcand server."""

from __future__ import annotations

import asyncio
import signal
import time

import numpy as np
import pytest
from conftest import free_port

from wamrt import keys
from wamrt.bus import Bus
from wamrt.config import Config, NodeConfig, ZenohConfig
from wamrt.messages import ArmState, DirectionalPoint, PendantCommand, SafetyStatus
from wamrt.runtime import Runtime
from wamrt.session import tool_config


@pytest.mark.skip(
    reason="issue 5 is open: in real time across processes the loop sees 10-20 ms stalls and the light "
    "wrist (J5-J7) loses stability on the way to the target; start-up, hold and fault detection work here, "
    "the lock-stepped in-process tests cover the rest"
)
async def test_driver_node_across_processes(start_daemon) -> None:
    can_port = free_port()
    emu = start_daemon(command=("emulate", "--port", str(can_port)), rig="emu")
    cfg = Config(
        rig="emu",
        zenoh=ZenohConfig(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[emu.endpoint]),
        nodes=[NodeConfig(name="wam-arm1", kind="wam", options={
            "arm": "arm1", "wake_settle_s": 0.2,
            "can": {"interface": "socketcand", "channel": "can0", "options": {"port": can_port}}})],
    )  # fmt: skip
    rt = Runtime(cfg)
    task = asyncio.create_task(rt.run())
    try:
        async with asyncio.timeout(20):
            await rt.ready.wait()
        async with await Bus.open(tool_config(cfg.zenoh)) as bus:
            states = bus.subscribe(keys.arm("emu", "arm1", "state"), ArmState, maxsize=4)

            async def state() -> ArmState:
                states.latest()
                return (await states.recv(timeout=5)).msg

            async with asyncio.timeout(20):  # start-up completes; the loop waits for Shift-activate
                while (s := await state()).phase != "waiting":
                    pass
            await bus.get(keys.arm("emu", "arm1", "pendant"), SafetyStatus, payload=PendantCommand(action="activate"))
            async with asyncio.timeout(5):
                while (s := await state()).safety != "ACTIVE":
                    pass
            await asyncio.sleep(0.5)  # the wrist sagged while idle (braked): the loop takes it back first
            q0 = np.array((await state()).q)
            await asyncio.sleep(0.5)
            assert np.abs(np.array((await state()).q) - q0).max() < 0.01  # holds against gravity
            pub = bus.publisher(keys.arm("emu", "arm1", "target"), DirectionalPoint)
            target = np.array([0.5, 0.0, 0.15])
            deadline = time.monotonic() + 20
            while True:  # a 10 Hz stream of directional points
                pub.put(DirectionalPoint(x=float(target[0]), y=float(target[1]), z=float(target[2])))
                await asyncio.sleep(0.1)
                s = await state()
                assert s.fault is None and s.safety == "ACTIVE", s
                if np.linalg.norm(np.array(s.tool) - target) < 0.005:
                    break
                assert time.monotonic() < deadline, f"tool at {s.tool}"
            # the emulator dies mid-loop: the driver stops commanding and reports it
            emu.proc.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            async with asyncio.timeout(5):
                while (s := await state()).fault is None:
                    pass
            assert time.monotonic() - killed < 1.0  # reported (the loop itself faults within 100 ms)
            assert s.phase == "faulted"
    finally:
        rt.request_stop("test")
        await task
