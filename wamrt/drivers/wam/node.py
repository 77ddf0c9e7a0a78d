"""The ``wam`` node: the WAM driver on the bus.

It opens the arm's CAN bus (any python-can interface: socketcand to ``wamrt emulate``, socketcan on a
real arm), runs libbarrett's start-up in a worker thread (operator messages go to the log and to
``wamrt/{rig}/arm/{arm}/safety``), then the 500 Hz control loop in its own thread. It publishes
``…/arm/{arm}/state`` (decimated), follows directional points on ``…/target`` (taken on zenoh's thread,
no asyncio hop) and answers commands on ``…/command`` (hold, move, home, recover after an E-stop).
A lost CAN link (nothing answers, or the socket failed) fails the node, so that the runtime's restart
policy reopens the bus and runs start-up again; the arm then waits for Shift-activate, as after power-up.
Two arms are two nodes on two buses.
"""

from __future__ import annotations

import asyncio
import time
from typing import Annotated, Any

import msgspec
import numpy as np
from msgspec import Meta

from wamrt import keys
from wamrt.backends.can.transport import open_bus
from wamrt.bus import Received, Request
from wamrt.config import CanConfig
from wamrt.drivers.kinematics import tool_position
from wamrt.drivers.wam.controller import ArmController
from wamrt.drivers.wam.loop import ControlLoop
from wamrt.drivers.wam.puckbus import PuckBus
from wamrt.drivers.wam.startup import StartupConfig, start_up
from wamrt.drivers.wam_params import SHOULDER_HEIGHT
from wamrt.errors import WamrtError
from wamrt.messages import ArmCommand, ArmState, DirectionalPoint, SafetyStatus
from wamrt.node import Node


class WamOptions(msgspec.Struct, forbid_unknown_fields=True):
    arm: str = "arm1"  # the [[arms]] entry whose CAN bus to use (else `can` below)
    can: dict[str, Any] = {}  # CanConfig fields when the arm is not in [[arms]]
    velocity_fault_mps: Annotated[float, Meta(gt=0)] | None = None
    torque_fault_nm: Annotated[float, Meta(gt=0)] | None = None
    target_timeout_s: Annotated[float, Meta(gt=0)] = 0.5
    state_rate_hz: Annotated[float, Meta(gt=0, le=500)] = 50.0
    max_bad_cycles: Annotated[int, Meta(ge=1)] = 50
    fifo_priority: Annotated[int, Meta(ge=1, le=99)] | None = None
    wake_settle_s: Annotated[float, Meta(ge=0)] = 1.0
    idle_timeout_s: Annotated[float, Meta(gt=0)] = 300.0


class WamNode(Node):
    kind = "wam"
    Options = WamOptions

    def _can(self) -> CanConfig:
        o: WamOptions = self.ctx.options  # type: ignore[assignment]
        for arm in self.ctx.config.arms:
            if arm.name == o.arm:
                return arm.can
        return msgspec.convert(o.can, CanConfig)

    async def configure(self) -> None:
        self.bus = await asyncio.to_thread(open_bus, self._can())
        self.pb = PuckBus(self.bus, self.ctx.options.arm)  # type: ignore[attr-defined]
        self.loop: ControlLoop | None = None
        self.controller: ArmController | None = None
        self.phase = "starting"
        self.message = ""

    async def start(self) -> None:
        o: WamOptions = self.ctx.options  # type: ignore[assignment]
        rig, bus = self.ctx.rig, self.ctx.bus
        self.state_pub = bus.publisher(keys.arm(rig, o.arm, "state"), ArmState)
        self.safety_pub = bus.publisher(keys.arm(rig, o.arm, "safety"), SafetyStatus)
        self.targets = bus.on(keys.arm(rig, o.arm, "target"), DirectionalPoint, self._on_target)
        self.commands = bus.queryable(keys.arm(rig, o.arm, "command"), ArmCommand)
        self._seq = 0

    def _on_target(self, r: Received[DirectionalPoint]) -> None:  # zenoh's thread
        if self.controller is not None:
            self.controller.set_point(np.array([r.msg.x, r.msg.y, r.msg.z]))

    def _report(self, text: str) -> None:
        o: WamOptions = self.ctx.options  # type: ignore[assignment]
        self.message = text
        self.log.info("%s", text)
        mode = self.loop.safety.name if self.loop is not None else "IDLE"
        self.safety_pub.put(SafetyStatus(arm=o.arm, mode=mode, source="driver", last_error=text, stamp=time.time()))

    def _event(self, kind: str, text: str) -> None:  # the loop's thread
        self._report(text)

    async def _start_up(self) -> None:
        o: WamOptions = self.ctx.options  # type: ignore[assignment]
        cfg = StartupConfig(
            wake_settle_s=o.wake_settle_s, idle_timeout_s=o.idle_timeout_s,
            velocity_fault_mps=o.velocity_fault_mps, torque_fault_nm=o.torque_fault_nm,
        )  # fmt: skip
        self.phase = "starting"
        info = await asyncio.to_thread(start_up, self.pb, cfg, self._report)
        self.controller = ArmController(info.model, target_timeout=o.target_timeout_s)
        self.loop = ControlLoop(
            self.pb, info, self.controller, max_bad_cycles=o.max_bad_cycles, fifo_priority=o.fifo_priority,
            on_event=self._event,
        )  # fmt: skip
        self.loop.start()
        self.phase = "running"

    async def _command(self, req: Request[ArmCommand]) -> ArmState:
        cmd = req.msg
        assert cmd is not None
        if cmd.action == "recover":
            if self.loop is not None:
                self.loop.stop()
            await self._start_up()
        elif self.controller is None or self.loop is None:
            raise WamrtError("the arm is not started yet")
        elif cmd.action == "hold":
            self.controller.hold()
        elif cmd.action == "home":
            self.controller.move_to(self.controller.home)
        elif cmd.action == "move":
            if len(cmd.q) != self.loop.info.dof:
                raise WamrtError(f"move needs {self.loop.info.dof} joint angles, got {len(cmd.q)}")
            self.controller.move_to(np.array(cmd.q))
        return self.state()

    def _loop_stats(self) -> dict[str, float]:
        """The loop's statistics, recomputed once a second: percentiles over thousands of samples at the
        state rate would take the GIL from the 500 Hz thread for nothing."""
        now = time.monotonic()
        if self.loop is not None and now - getattr(self, "_stats_at", -1e9) >= 1.0:
            self._stats_at = now
            self._stats = {k: round(v, 4) for k, v in self.loop.stats.summary().items()}
        return getattr(self, "_stats", {})

    def state(self) -> ArmState:
        o: WamOptions = self.ctx.options  # type: ignore[assignment]
        self._seq += 1
        if self.loop is None or self.controller is None:
            return ArmState(arm=o.arm, phase=self.phase, message=self.message, seq=self._seq, stamp=time.time())
        s = self.loop.snapshot()
        tool = tool_position(s.q, self.loop.info.model) + np.array([0, 0, SHOULDER_HEIGHT])
        phase = "faulted" if s.fault else ("running" if s.safety.name == "ACTIVE" else "waiting")
        return ArmState(
            arm=o.arm, phase=phase, safety=s.safety.name, mode=self.controller.mode,  # type: ignore[arg-type]
            q=s.q.round(5).tolist(), qd=s.qd.round(4).tolist(), tau=s.tau.round(3).tolist(),
            tool=tool.round(5).tolist(), stale_target=self.controller.stale, fault=s.fault,
            fault_at=self.loop.fault_at, message=self.message,
            loop=self._loop_stats(), seq=self._seq, stamp=time.time(),
        )  # fmt: skip

    async def run(self) -> None:
        o: WamOptions = self.ctx.options  # type: ignore[assignment]
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.commands.serve(self._command))
            await self._start_up()
            async for _ in self.ctx.every(1.0 / o.state_rate_hz):
                self.state_pub.put(self.state())
                if self.loop is not None and self.loop.link_lost:
                    # The arm is already unpowered (zero torques, the module asked to idle). Failing the
                    # node lets its restart policy reopen the bus and run start-up again (back-off between
                    # tries); the arm then waits for Shift-activate, as after power-up.
                    self.state_pub.put(self.state())
                    raise WamrtError(f"{self.loop.fault}; reconnecting (the node restarts)")
                if self.loop is not None and not self.loop.running and self.loop.fault is None:
                    raise WamrtError("the control loop thread ended")

    async def stop(self) -> None:
        if getattr(self, "loop", None) is not None:
            self.loop.stop()
        for item in ("targets", "commands", "state_pub", "safety_pub"):
            if getattr(self, item, None) is not None:
                getattr(self, item).close()
        if getattr(self, "bus", None) is not None:
            self.bus.shutdown()
