"""The ``wam`` node: the WAM driver on the bus.

It opens the arm's CAN bus (any python-can interface: socketcand to ``wamrt emulate``, socketcan on a
real arm), runs libbarrett's start-up in a worker thread (operator messages go to the log and to
``wamrt/{rig}/arm/{arm}/safety``), then the 500 Hz control loop in its own thread. It publishes
``…/arm/{arm}/state`` (decimated), follows directional points on ``…/target`` (taken on zenoh's thread,
no asyncio hop; one owner of the stream at a time, stamped after the activation edge: targets.py) and
answers commands on ``…/command`` (hold, move, home; recover only a faulted arm or a lost link).
Until the arm answers (not powered yet, no emulator) and after a lost CAN link (nothing answers, or the
socket failed: the loop has stopped commanding within 100 ms), the node reopens the bus and runs start-up
again with back-off (0.5 s doubling to 5 s), saying why on ``…/state`` and ``…/safety``; the daemon stays
up, and the arm then waits for Shift-activate, as after power-up.
Two arms are two nodes on two buses.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import cast

import can
import msgspec
import numpy as np

from wamrt import keys
from wamrt.arm.kinematics import tool_position
from wamrt.arm.params import SHOULDER_HEIGHT
from wamrt.backends.can.transport import open_bus
from wamrt.bus import Received, Request
from wamrt.config import CanConfig
from wamrt.drivers.wam.controller import ArmController
from wamrt.drivers.wam.loop import ControlLoop
from wamrt.drivers.wam.options import WamOptions
from wamrt.drivers.wam.puckbus import PuckBus
from wamrt.drivers.wam.startup import StartupConfig, start_up
from wamrt.errors import WamrtError
from wamrt.logs import RateLimitedLog
from wamrt.messages import ArmCommand, ArmState, DirectionalPoint, SafetyModeName, SafetyStatus
from wamrt.node import Node


class WamNode(Node[WamOptions]):
    kind = "wam"
    bus: can.BusABC | None = None  # opened (and reopened after a lost link) by _connect
    pb: PuckBus | None = None
    loop: ControlLoop | None = None
    controller: ArmController | None = None

    def _can(self) -> CanConfig:
        o = self.ctx.options
        for arm in self.ctx.config.arms:
            if arm.name == o.arm:
                return arm.can
        return msgspec.convert(o.can, CanConfig)

    async def configure(self) -> None:
        self.phase = "starting"
        self.message = ""
        self.link_fault: str | None = None  # why the link was lost, while reconnecting
        self._restart = asyncio.Lock()  # start-up, reconnection and `recover` one at a time
        self._retry_log = RateLimitedLog(self.log, interval=30.0)
        self._stats_at = -1e9
        self._stats: dict[str, float] = {}

    async def start(self) -> None:
        o = self.ctx.options
        rig, bus = self.ctx.rig, self.ctx.bus
        self.state_pub = bus.publisher(keys.arm(rig, o.arm, "state"), ArmState)
        self.safety_pub = bus.publisher(keys.arm(rig, o.arm, "safety"), SafetyStatus)
        self.targets = bus.on(keys.arm(rig, o.arm, "target"), DirectionalPoint, self._on_target)
        self.commands = bus.queryable(keys.arm(rig, o.arm, "command"), ArmCommand)
        self._seq = 0

    def _on_target(self, r: Received[DirectionalPoint]) -> None:  # zenoh's thread
        if self.controller is not None:
            m = r.msg
            self.controller.offer(np.array([m.x, m.y, m.z]), source=m.source, seq=m.seq, stamp=m.stamp)

    def _mode(self) -> SafetyModeName:
        """The safety module's mode as the loop last read it (IDLE before there is a loop)."""
        return cast(SafetyModeName, self.loop.safety.name) if self.loop is not None else "IDLE"

    def _report(self, text: str) -> None:
        o = self.ctx.options
        self.message = text
        self.log.info("%s", text)
        self.safety_pub.put(
            SafetyStatus(arm=o.arm, mode=self._mode(), source="driver", last_error=text, stamp=time.time())
        )

    def _event(self, kind: str, text: str) -> None:  # the loop's thread
        if kind in ("timing", "refused"):
            if kind == "refused" or "degraded" in text or "without margin" in text:
                self.log.warning("%s (on a VM whose idle cores halt, `wamrt idle-poll` helps: docs/realtime.md)", text)
            else:
                self.log.info("%s", text)
            self.message = text
            self._set_status()
            o = self.ctx.options
            self.safety_pub.put(
                SafetyStatus(arm=o.arm, mode=self._mode(), source="driver", last_error=text, stamp=time.time())
            )
            return
        self._report(text)

    def _set_status(self) -> None:
        """The node's one-line status for `wamrt nodes`: the control rate and the loop's scheduling."""
        loop = self.loop
        if loop is None:
            self.ctx.status = self.phase
            return
        rate = f"{1 / loop.period:.0f} Hz"
        if loop.refusal:
            rate = f"REFUSED ({loop.refusal})"
        elif loop.period > loop.governor.nominal:
            rate += f" (degraded from {1 / loop.governor.nominal:.0f} Hz)"
        self.ctx.status = f"{rate}, {loop.realtime}"

    async def _start_up(self) -> None:
        o = self.ctx.options
        assert self.pb is not None
        self.phase = "starting"
        info = await asyncio.to_thread(start_up, self.pb, StartupConfig(options=o), self._report)
        self.controller = ArmController(info.model, gains=o.gains(info.model), target_timeout=o.target_timeout_s)
        self.loop = ControlLoop(
            self.pb,
            info,
            self.controller,
            period=o.period_s,
            max_bad_cycles=o.max_bad_cycles,
            safety_timeout=o.safety_timeout_s,
            fifo_priority=o.fifo_priority,
            lock_memory=o.lock_memory,
            on_event=self._event,
            adaptive=o.adaptive_period,
            max_period=max(o.max_period_s, o.period_s),
        )
        self.loop.start()
        self.phase = "running"
        self._set_status()

    def _close_bus(self) -> None:
        if self.loop is not None:
            self.loop.stop()
        self.loop, self.controller = None, None
        if self.bus is not None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
        self.bus, self.pb = None, None

    async def _connect(self) -> None:
        """Open the bus and run start-up, again and again with back-off until the arm answers."""
        o = self.ctx.options
        delay, tries = o.retry_min_s, 0
        while True:
            self.phase = "reconnecting" if self.link_fault else "starting"
            try:
                await asyncio.to_thread(self._close_bus)  # joins the loop thread: not on the event loop
                self.bus = await asyncio.to_thread(open_bus, self._can())
                self.pb = PuckBus(self.bus, o.arm)
                await self._start_up()
                if tries:
                    self._report(f"the arm answers again after {tries} tries: press Shift+Activate")
                self.link_fault = None
                return
            except WamrtError as err:
                tries += 1
                text = f"{self.link_fault + '; ' if self.link_fault else ''}waiting for the arm: {err}"
                self.message = f"{text} (try {tries}, again in {delay:g} s)"
                self._retry_log.warning(str(err), self.message)
                self.safety_pub.put(
                    SafetyStatus(arm=o.arm, mode="IDLE", source="driver", last_error=self.message, stamp=time.time())
                )
            await asyncio.sleep(delay)
            delay = min(2 * delay, o.retry_max_s)

    def recoverable(self) -> str | None:
        """None if ``recover`` may run now (the loop faulted, or the link lost), else why not."""
        loop = self.loop
        if self.link_fault is not None or (loop is not None and (loop.fault is not None or loop.link_lost)):
            return None
        if loop is None:
            return f"recover refused: the arm is {self.phase}, not faulted"
        return f"recover refused: the arm is not faulted (safety module {loop.safety.name}); nothing to recover"

    async def _command(self, req: Request[ArmCommand]) -> ArmState:
        cmd = req.msg
        assert cmd is not None
        if cmd.action == "recover":
            # Only a faulted arm: a recover restarts the loop, which must never drop an arm that is held.
            # The old loop ends with zero torques and the module asked to idle (ControlLoop.stop), then
            # start-up runs again and waits for the operator's Shift+Activate.
            if (why := self.recoverable()) is not None:
                raise WamrtError(why)
            async with self._restart:
                if (why := self.recoverable()) is not None:  # another recover got there first
                    raise WamrtError(why)
                await self._connect()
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
        if self.loop is not None and now - self._stats_at >= 1.0:
            self._stats_at = now
            self._stats = {k: round(v, 4) for k, v in self.loop.stats.summary().items()}
            self._stats["cpu_share"] = round(self.loop.cpu_share(), 4)
            self._set_status()
        return self._stats

    def state(self) -> ArmState:
        o = self.ctx.options
        self._seq += 1
        if self.loop is None or self.controller is None:
            return ArmState(
                arm=o.arm,
                phase=self.phase,
                fault=self.link_fault,
                message=self.message,
                seq=self._seq,
                stamp=time.time(),
            )
        loop = self.loop
        s = loop.snapshot()
        tool = tool_position(s.q, loop.info.model) + np.array([0, 0, SHOULDER_HEIGHT])
        phase = (
            "faulted"
            if s.fault
            else "refused"
            if loop.refusal
            else "running"
            if s.safety.name == "ACTIVE"
            else "waiting"
        )
        return ArmState(
            arm=o.arm,
            phase=phase,
            safety=cast(SafetyModeName, s.safety.name),
            mode=self.controller.mode,
            q=s.q.round(5).tolist(),
            qd=s.qd.round(4).tolist(),
            tau=s.tau.round(3).tolist(),
            tool=tool.round(5).tolist(),
            stale_target=self.controller.stale,
            fault=s.fault,
            fault_at=loop.fault_at,
            message=self.message,
            loop=self._loop_stats(),
            seq=self._seq,
            stamp=time.time(),
            period_s=loop.period,
            reply_window_s=round(loop.reply_window, 6),
            timing=loop.timing.reason,
            refused=loop.refusal,
            realtime=loop.realtime,
            target_owner=self.controller.arbiter.owner,
            targets_rejected=self.controller.arbiter.rejected_total,
            target_rejection=self.controller.arbiter.last_rejection,
        )

    async def _publish(self) -> None:
        o = self.ctx.options
        async for _ in self.ctx.every(1.0 / o.state_rate_hz):
            self.state_pub.put(self.state())

    async def run(self) -> None:
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.commands.serve(self._command))
            tg.create_task(self._publish())
            async with self._restart:
                await self._connect()
            async for _ in self.ctx.every(0.02):
                loop = self.loop
                if loop is not None and loop.link_lost:
                    # The arm is already unpowered (zero torques, the module asked to idle): reconnect.
                    async with self._restart:
                        self.link_fault = loop.fault
                        self.state_pub.put(self.state())
                        self.log.error("%s: reconnecting", loop.fault)
                        await self._connect()
                elif loop is not None and not loop.running and loop.fault is None and not self._restart.locked():
                    raise WamrtError("the control loop thread ended")

    async def stop(self) -> None:
        await asyncio.to_thread(self._close_bus)  # stops the loop thread: not on the event loop
