"""``wamrt demo``: the main job on embedded defaults.

What exists today is the runtime spine, so that is what the demo runs: a daemon with its nodes on a
private loopback endpoint, a monitor that watches every wamrt message the way an operator would, a
clean SIGTERM-style stop, and a short report. The arm emulator, skeleton source, intervention state
machine and learner join the demo as they are built (issues 3-9).
"""

from __future__ import annotations

import asyncio
import collections
import time

from wamrt import keys
from wamrt.aio import wait_first
from wamrt.bus import Bus
from wamrt.config import Config, NodeConfig, ZenohConfig
from wamrt.runtime import Runtime
from wamrt.session import free_loopback_port, tool_config


def demo_config(port: int) -> Config:
    return Config(
        rig="demo",
        zenoh=ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]),
        nodes=[NodeConfig(name="system", kind="system")],
    )


async def run_demo(duration: float = 3.0) -> int:
    cfg = demo_config(free_loopback_port())
    runtime = Runtime(cfg)
    t0 = time.monotonic()
    counts: collections.Counter[str] = collections.Counter()
    async with asyncio.TaskGroup() as tg:
        daemon = tg.create_task(runtime.run())
        await wait_first(runtime.ready.wait(), asyncio.shield(daemon))
        if daemon.done():  # it could not start: its exception propagates
            return daemon.result()
        t_up = time.monotonic() - t0
        async with await Bus.open(tool_config(cfg.zenoh), "the demo monitor's session") as monitor:
            sub = monitor.subscribe(f"{keys.rig_prefix(cfg.rig)}/**", None, maxsize=10_000)
            nodes = await monitor.alive(keys.node_token(cfg.rig, "*"))
            end = asyncio.get_running_loop().time() + duration
            while (left := end - asyncio.get_running_loop().time()) > 0:
                try:
                    r = await sub.recv(timeout=left)
                except TimeoutError:
                    break
                counts[type(r.msg).__name__] += 1
        t_stop = time.monotonic()
        runtime.request_stop("demo finished")
        code = await daemon
    print("wamrt demo (runtime spine only: emulator, skeleton, FSM and learner are not built yet)")
    print(f"  daemon up in {t_up * 1e3:.1f} ms; live nodes: {', '.join(n.rsplit('/', 1)[-1] for n in nodes)}")
    print(
        f"  monitored {sum(counts.values())} messages in {duration:.1f} s: "
        + ", ".join(f"{k} x{v}" for k, v in sorted(counts.items()))
    )
    print(f"  graceful stop in {(time.monotonic() - t_stop) * 1e3:.1f} ms, exit code {code}")
    return code
