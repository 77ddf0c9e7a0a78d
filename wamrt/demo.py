"""``wamrt demo``: the main job on embedded defaults, no hardware and no config file.

What exists today is the runtime spine and the emulated arm, so that is what the demo runs: a daemon on
a private loopback endpoint hosting the ``system`` node and an emulated WAM (pucks and safety module on
a socketcand server on 127.0.0.1), a monitor that watches every wamrt message as an operator would, a
pendant Shift+Activate over zenoh, and a clean SIGTERM-style stop. With no WAM driver polling positions
yet (issue 5), the emulated safety module does what the real one does: it idles the arm with a
heartbeat fault. Then the paper's nominal straight-line trajectory runs in the MuJoCo scene: it knocks
both bottles (the reason for the user's intervention), and a top view is written. The skeleton source,
intervention state machine and learner join as they are built.
"""

from __future__ import annotations

import asyncio
import collections
import time
from pathlib import Path

from wamrt import keys
from wamrt.aio import wait_first
from wamrt.bus import Bus
from wamrt.config import Config, NodeConfig, ZenohConfig
from wamrt.messages import PendantCommand, SafetyStatus
from wamrt.runtime import Runtime
from wamrt.session import free_loopback_port, tool_config

ARM = "arm1"


def demo_config(port: int, can_port: int) -> Config:
    return Config(
        rig="demo",
        zenoh=ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]),
        nodes=[
            NodeConfig(name="system", kind="system"),
            NodeConfig(name=f"emulator-{ARM}", kind="emulator", options={"arm": ARM, "port": can_port}),
        ],
    )


ALPHA = 0.1  # reward weight per metre of tool path (DESIGN.md §4, eq. 5)


def nominal_pass(out_dir: Path) -> str:
    """The paper's nominal straight line in the MuJoCo scene: what it knocks, its reward, a top view."""
    from wamrt.backends.emulator.mujoco_model import single_arm_scene
    from wamrt.backends.emulator.mujoco_plant import MujocoScene
    from wamrt.backends.emulator.render import top_view
    from wamrt.backends.emulator.task_pass import run_pass

    scene = MujocoScene(single_arm_scene())
    start = scene.bottle_positions()
    r = run_pass(scene)
    reward = -ALPHA * r.path_length - len(r.knocked)  # eq. 5
    plot = top_view(r.tool_path, r.bottles, start, r.knocked, out_dir / "nominal_pass.png",
                    title=f"nominal line: B = {len(r.knocked)}, R = {reward:.3f}")  # fmt: skip
    return (
        f"  nominal straight line A1 -> B1 in MuJoCo: bottles knocked B = {len(r.knocked)}"
        f" ({', '.join(r.knocked) or 'none'}), path {r.path_length:.3f} m, reward R = {reward:.3f}\n"
        f"  top view written to {plot}"
    )


async def run_demo(duration: float = 3.0, out_dir: str = "wamrt-demo") -> int:
    can_port = free_loopback_port()
    cfg = demo_config(free_loopback_port(), can_port)
    runtime = Runtime(cfg)
    t0 = time.monotonic()
    counts: collections.Counter[str] = collections.Counter()
    modes: list[str] = []
    async with asyncio.TaskGroup() as tg:
        daemon = tg.create_task(runtime.run())
        await wait_first(runtime.ready.wait(), asyncio.shield(daemon))
        if daemon.done():  # it could not start: its exception propagates
            return daemon.result()
        t_up = time.monotonic() - t0
        async with await Bus.open(tool_config(cfg.zenoh), "the demo monitor's session") as monitor:
            sub = monitor.subscribe(f"{keys.rig_prefix(cfg.rig)}/**", None, maxsize=10_000)
            nodes = await monitor.alive(keys.node_token(cfg.rig, "*"))
            (reply,) = await monitor.get(
                keys.arm(cfg.rig, ARM, "pendant"), SafetyStatus, payload=PendantCommand(action="activate")
            )
            end = asyncio.get_running_loop().time() + duration
            while (left := end - asyncio.get_running_loop().time()) > 0:
                try:
                    r = await sub.recv(timeout=left)
                except TimeoutError:
                    break
                counts[type(r.msg).__name__] += 1
                if isinstance(r.msg, SafetyStatus) and (not modes or modes[-1] != r.msg.mode):
                    modes.append(r.msg.mode)
                    last = r.msg
        t_stop = time.monotonic()
        runtime.request_stop("demo finished")
        code = await daemon
    names = ", ".join(n.rsplit("/", 1)[-1] for n in nodes)
    print("wamrt demo: runtime spine + emulated WAM (driver, skeleton, FSM and learner are not built yet)")
    print(f"  daemon up in {t_up * 1e3:.1f} ms; live nodes: {names}")
    print(f"  emulated wam7w {ARM!r} on socketcand 127.0.0.1:{can_port}, bus can0")
    print(f"  pendant Shift+Activate -> {reply.msg.mode if reply.msg else reply.error}")
    if modes:
        why = f" ({last.last_error})" if last.last_error else ""
        print(f"  safety module: {' -> '.join(modes)}{why}")
        print("  (no WAM driver polls positions yet: the module idles the arm, as a real one would)")
    print(
        f"  monitored {sum(counts.values())} messages in {duration:.1f} s: "
        + ", ".join(f"{k} x{v}" for k, v in sorted(counts.items()))
    )
    print(f"  graceful stop in {(time.monotonic() - t_stop) * 1e3:.1f} ms, exit code {code}")
    print(nominal_pass(Path(out_dir)))
    return code
