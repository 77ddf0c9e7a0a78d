"""The ``emulator`` node: one emulated arm served on a socketcand-protocol server on loopback.

The driver (or python-can's ``can.logger`` / ``can.player`` / ``can.viewer``, or anything else that
speaks python-can's ``socketcand`` interface) connects from other processes. The node publishes the
safety module's state on ``wamrt/{rig}/arm/{arm}/safety`` on every change and every second, and answers
pendant actions on ``wamrt/{rig}/arm/{arm}/pendant`` (``wamrt pendant idle|activate|estop|release``).
"""

from __future__ import annotations

import asyncio
import time
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from wamrt import keys
from wamrt.backends.can.hub import CanHub
from wamrt.backends.can.recording import HubRecorder
from wamrt.backends.can.socketcand import SocketcandServer
from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.link import HubLink
from wamrt.bus import Request
from wamrt.messages import PendantCommand, SafetyStatus
from wamrt.node import Node

DEFAULT_PORT = 29536


class EmulatorOptions(msgspec.Struct, forbid_unknown_fields=True):
    arm: str = "arm1"
    model: Literal["wam7w", "wam7g", "wam4"] = "wam7w"
    host: Literal["127.0.0.1", "localhost"] = "127.0.0.1"  # loopback only
    port: Annotated[int, Meta(ge=0, le=65535)] = DEFAULT_PORT
    channel: str = "can0"
    vers: Annotated[int, Meta(ge=0)] = 200  # motor puck firmware
    safety_vers: Annotated[int, Meta(ge=0)] = 200
    heartbeat_timeout_s: Annotated[float, Meta(gt=0)] = 0.05
    wake_delay_s: Annotated[float, Meta(ge=0)] = 0.05
    start_in_estop: bool = False
    bus_limit: bool = True  # frames beyond 1 Mbit/s are delayed as on a real bus
    log: str | None = None  # record all traffic (.log candump, .asc, .blf, ...)
    status_interval_s: Annotated[float, Meta(gt=0)] = 1.0


def safety_status(arm_name: str, arm: EmulatedArm, seq: int) -> SafetyStatus:
    sm = arm.safety
    state = arm.pendant_state()
    levels = {f: getattr(state, f).name for f in ("velocity", "torque", "voltage", "heartbeat", "other")}
    return SafetyStatus(
        arm=arm_name,
        mode=sm.mode.name,  # type: ignore[arg-type]
        levels=levels,
        faults=sm.faults.latched(),
        last_error=sm.last_error,
        display=state.display,
        estop_latched=sm.estop_latched,
        zeroed=sm.values["ZERO"] == 1,
        bus_voltage=float(sm.values["VBUS"]),
        speed=round(sm.speed, 4),
        seq=seq,
        stamp=time.time(),
    )


class EmulatorNode(Node):
    kind = "emulator"
    Options = EmulatorOptions

    async def configure(self) -> None:
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        self.hub = CanHub(o.channel, limit=o.bus_limit)
        self.arm = EmulatedArm(
            o.model,
            vers=o.vers,
            safety_vers=o.safety_vers,
            heartbeat_timeout=o.heartbeat_timeout_s,
            wake_delay=o.wake_delay_s,
            start_in_estop=o.start_in_estop,
        )
        self.server = SocketcandServer(o.host, o.port, {o.channel: self.hub})
        self.recorder = HubRecorder(self.hub, o.log) if o.log else None

    async def start(self) -> None:
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        await self.server.start()
        self.link = HubLink(self.arm, self.hub)
        self.status_pub = self.ctx.bus.publisher(keys.arm(self.ctx.rig, o.arm, "safety"), SafetyStatus)
        self.pendant_q = self.ctx.bus.queryable(keys.arm(self.ctx.rig, o.arm, "pendant"), PendantCommand)
        self.log.info(
            "emulated %s %r on socketcand %s:%d bus %s", o.model, o.arm, o.host, self.server.port, o.channel
        )
        self._seq = 0

    def status(self) -> SafetyStatus:
        self._seq += 1
        return safety_status(self.ctx.options.arm, self.arm, self._seq)  # type: ignore[attr-defined]

    async def _pendant(self, req: Request[PendantCommand]) -> SafetyStatus:
        assert req.msg is not None
        self.arm.pendant(req.msg.action)
        status = self.status()
        self.status_pub.put(status)
        return status

    async def run(self) -> None:
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self.pendant_q.serve(self._pendant))
            last_key: tuple[object, ...] = ()
            last_sent = 0.0
            reported_errors = 0
            async for _ in self.ctx.every(0.01):
                sm = self.arm.safety
                key = (sm.mode, tuple(sm.faults.latched()), self.arm.pendant_state(), sm.last_error)
                now = time.monotonic()
                if key != last_key or now - last_sent >= o.status_interval_s:
                    self.status_pub.put(self.status())
                    last_key, last_sent = key, now
                if self.link.errors != reported_errors:
                    reported_errors = self.link.errors
                    self.log.warning("emulator link errors so far: %d", reported_errors)

    async def stop(self) -> None:
        for closer in (getattr(self, "link", None), getattr(self, "recorder", None)):
            if closer is not None:
                closer.close()
        server = getattr(self, "server", None)
        if server is not None:
            await server.close()
        for item in (getattr(self, "status_pub", None), getattr(self, "pendant_q", None)):
            if item is not None:
                item.close()
