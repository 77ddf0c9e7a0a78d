"""The ``emulator`` node: one emulated arm on a CAN bus.

By default the arm is served on a socketcand-protocol server on loopback, so the driver (or python-can's
``can.logger`` / ``can.player`` / ``can.viewer``, or anything else speaking python-can's ``socketcand``
interface) connects from other processes. With ``interface`` set to another python-can interface
(``socketcan`` on ``vcan0`` where the machine has it, ``virtual`` inside one process, ...) the arm joins
that bus instead. The node publishes the safety module's state on ``wamrt/{rig}/arm/{arm}/safety`` on
every change and every second, the bus load on ``.../bus`` every second, and answers pendant actions on
``wamrt/{rig}/arm/{arm}/pendant`` (``wamrt pendant idle|activate|estop|release``).
"""

from __future__ import annotations

import asyncio
import time
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from wamrt import keys
from wamrt.backends.can.hub import CanHub, FaultInjection
from wamrt.backends.can.recording import HubRecorder
from wamrt.backends.can.socketcand import ThreadedSocketcandServer
from wamrt.backends.can.transport import open_bus
from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.link import BusLink, HubLink
from wamrt.backends.emulator.mujoco_model import dual_arm_scene, single_arm_scene
from wamrt.backends.emulator.mujoco_plant import MujocoScene, scenes
from wamrt.backends.emulator.plant import JointDynamicsPlant, Plant
from wamrt.bus import Request
from wamrt.config import CanConfig
from wamrt.errors import WamrtError
from wamrt.messages import BottleState, CanBusLoad, PendantCommand, SafetyStatus
from wamrt.node import Node

DEFAULT_PORT = 29536


class EmulatorOptions(msgspec.Struct, forbid_unknown_fields=True):
    arm: str = "arm1"
    model: Literal["wam7w", "wam7g", "wam4"] = "wam7w"
    interface: str = "socketcand"  # serve socketcand; any other python-can interface: join that bus
    can_options: dict[str, object] = {}  # extra can.Bus() arguments for a python-can interface
    host: Literal["127.0.0.1", "localhost"] = "127.0.0.1"  # loopback only
    port: Annotated[int, Meta(ge=0, le=65535)] = DEFAULT_PORT
    channel: str = "can0"
    vers: Annotated[int, Meta(ge=0)] = 200  # motor puck firmware
    safety_vers: Annotated[int, Meta(ge=0)] = 200
    heartbeat_timeout_s: Annotated[float, Meta(gt=0)] = 0.05
    wake_delay_s: Annotated[float, Meta(ge=0)] = 0.05
    start_in_estop: bool = False
    bus_limit: bool = True  # frames beyond 1 Mbit/s are delayed as on a real bus
    # How far a frame may finish ahead of its wire time before it is held back: 1 ms (the default) lets an
    # idle bus deliver at once; 0 is the strict model, every frame delivered at its transmit-complete time,
    # as a real 1 Mbit/s bus would (GET P and seven replies ≈ 0.6 ms, two torque frames ≈ 0.2 ms more).
    bus_slack_s: Annotated[float, Meta(ge=0, le=0.01)] = 1e-3
    log: str | None = None  # record all traffic (.log candump, .asc, .blf, ...)
    status_interval_s: Annotated[float, Meta(gt=0)] = 1.0
    # MuJoCo backend: the scene this arm is in, and which of its arms it is (dual: 1 or 2).
    scene: Literal["single", "dual"] = "single"
    scene_arm: Annotated[int, Meta(ge=1, le=2)] = 1
    # Dual scene only: emulate this arm alone where the dual scene puts it, with its own bottles (one
    # emulator process per arm; see mujoco_model.dual_arm_scene).
    scene_split: bool = False
    bottles: bool = True
    timestep_s: Annotated[float, Meta(gt=0, le=0.01)] = 1e-3
    viewer: bool = False  # MuJoCo's passive viewer, where a display exists
    # SCHED_FIFO for the clock (physics) and socketcand threads, where permitted: a starved emulator would
    # answer late and time out its own host (runtime.md §7: FIFO on every latency-critical thread or none)
    fifo_priority: Annotated[int, Meta(ge=1, le=99)] | None = None
    # Fault injection on the bus (tests, soaks): frames lost / damaged (error frames) / late at these rates, seeded.
    inject_loss: Annotated[float, Meta(ge=0, le=1)] = 0.0
    inject_corrupt: Annotated[float, Meta(ge=0, le=1)] = 0.0
    inject_delay: Annotated[float, Meta(ge=0, le=1)] = 0.0  # frames delivered late ...
    inject_delay_s: Annotated[float, Meta(ge=0, le=1)] = 0.003  # ... by this much
    inject_seed: int = 0


def open_viewer(scene: MujocoScene | None):  # type: ignore[no-untyped-def]
    """MuJoCo's passive viewer on *scene*; a clear error where there is no display or no MuJoCo plant."""
    import os

    if scene is None:
        raise WamrtError("viewer: only the mujoco backend has something to show")
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise WamrtError("viewer: no display here (DISPLAY/WAYLAND_DISPLAY unset); render offscreen instead")
    import mujoco.viewer

    return mujoco.viewer.launch_passive(scene.model, scene.data)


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
    backends = ("mujoco", "kinematic")  # the plant: MuJoCo physics (default) or joint dynamics

    def _plant(self, o: EmulatorOptions) -> Plant:
        if self.ctx.cfg.backend == "kinematic":
            return JointDynamicsPlant(o.model)
        if o.scene == "dual" and o.model != "wam7w":
            raise WamrtError("the dual-arm scene has two wam7w arms")
        spec = (
            dual_arm_scene(o.timestep_s, o.bottles, only=f"arm{o.scene_arm}" if o.scene_split else None)
            if o.scene == "dual"
            else single_arm_scene(o.timestep_s, o.bottles, o.model)
        )
        split = f":arm{o.scene_arm}" if o.scene == "dual" and o.scene_split else ""
        self._scene_key = f"{o.scene}{split}:{o.model}:{o.timestep_s}:{o.bottles}"
        scene = scenes.acquire(self._scene_key, lambda: MujocoScene(spec))
        self.scene = scene
        return scene.arms[f"arm{o.scene_arm}"]

    async def configure(self) -> None:
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        faults = (FaultInjection(o.inject_loss, o.inject_corrupt, o.inject_seed, delay=o.inject_delay,
                                 delay_s=o.inject_delay_s)
                  if o.inject_loss or o.inject_corrupt or o.inject_delay else None)  # fmt: skip
        self.hub = CanHub(o.channel, limit=o.bus_limit, slack=o.bus_slack_s, faults=faults)
        self.scene: MujocoScene | None = None
        self.arm = EmulatedArm(
            o.model,
            self._plant(o),
            vers=o.vers,
            safety_vers=o.safety_vers,
            heartbeat_timeout=o.heartbeat_timeout_s,
            wake_delay=o.wake_delay_s,
            start_in_estop=o.start_in_estop,
        )
        if o.log and o.interface != "socketcand":
            raise WamrtError(f"log: recording is done on the socketcand hub; on {o.interface} use can.logger")
        # The server gets its own thread and event loop: frames from the driver must not queue behind this
        # process's zenoh and asyncio work (runtime.md §7: the socketcand server embedded, on its own).
        self.server: ThreadedSocketcandServer | None = None
        self.can_bus = None
        if o.interface == "socketcand":
            self.server = ThreadedSocketcandServer(o.host, o.port, {o.channel: self.hub}, fifo_priority=o.fifo_priority)
        else:
            self.can_bus = open_bus(CanConfig(interface=o.interface, channel=o.channel, options=o.can_options))
        self.recorder = HubRecorder(self.hub, o.log) if o.log else None
        self.viewer = None
        if o.viewer:
            self.viewer = open_viewer(self.scene)

    async def start(self) -> None:
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        if self.server is not None:
            await asyncio.to_thread(self.server.start)
            # The host is another process: its torque frames advance the plant (on the server's thread, where
            # they arrive anyway), the clock thread ticks every 2 ms for the safety checks and an idle bus.
            self.arm.step_on_torques, self.arm.max_lag = True, 0.0015
            self.link: HubLink | BusLink = HubLink(self.arm, self.hub, tick_period=2e-3, fifo_priority=o.fifo_priority)
            where = f"socketcand {o.host}:{self.server.port}"
        else:
            self.link = BusLink(self.arm, self.can_bus)  # type: ignore[arg-type]
            where = f"python-can {o.interface}"
        self.load_pub = self.ctx.bus.publisher(keys.arm(self.ctx.rig, o.arm, "bus"), CanBusLoad)
        # One node per scene reports its bottles: the one driving the scene's first arm.
        first = o.scene_arm == 1 or o.scene_split
        self.bottles_pub = (
            self.ctx.bus.publisher(f"{keys.rig_prefix(self.ctx.rig)}/scene/bottles", BottleState)
            if self.scene is not None and first
            else None
        )
        self.status_pub = self.ctx.bus.publisher(keys.arm(self.ctx.rig, o.arm, "safety"), SafetyStatus)
        self.pendant_q = self.ctx.bus.queryable(keys.arm(self.ctx.rig, o.arm, "pendant"), PendantCommand)
        self.reset_q = (
            self.ctx.bus.queryable(f"{keys.rig_prefix(self.ctx.rig)}/scene/reset")
            if self.scene is not None and first else None
        )  # fmt: skip
        self.log.info("emulated %s %r on %s bus %s", o.model, o.arm, where, o.channel)
        self._seq = 0

    def status(self) -> SafetyStatus:
        self._seq += 1
        return safety_status(self.ctx.options.arm, self.arm, self._seq)  # type: ignore[attr-defined]

    def bus_load(self) -> CanBusLoad:
        """The hub's counters (socketcand) or the frames the arm saw and sent (python-can bus)."""
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        s = self.hub.load()
        return CanBusLoad(
            arm=o.arm, bitrate=self.hub.bitrate, frames=s.frames or self.arm.frames_in + self.arm.frames_out,
            frames_per_s=round(s.frames_per_s, 1), bits_per_s=round(s.bits_per_s, 1),
            utilisation=round(s.utilisation, 4), delayed=s.delayed, dropped=s.dropped,
            max_delay_s=s.max_delay, stamp=time.time(),
        )  # fmt: skip

    def bottle_state(self) -> BottleState:
        assert self.scene is not None
        knocked = self.scene.bottles_knocked()
        positions = {k: [round(float(x), 4) for x in v] for k, v in self.scene.bottle_positions().items()}
        o: EmulatorOptions = self.ctx.options  # type: ignore[assignment]
        part = f"arm{o.scene_arm}" if o.scene == "dual" and o.scene_split else ""
        return BottleState(knocked=knocked, count=len(knocked), positions=positions, scene=part, stamp=time.time())

    async def _reset_scene(self, req: Request) -> BottleState:  # type: ignore[type-arg]
        """``wamrt/{rig}/scene/reset``: the bottles stood up again (an emulator-only operator action)."""
        assert self.scene is not None
        self.scene.reset_bottles()
        state = self.bottle_state()
        if self.bottles_pub is not None:
            self.bottles_pub.put(state)
        return state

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
            if self.reset_q is not None:
                tg.create_task(self.reset_q.serve(self._reset_scene))
            last_key: tuple[object, ...] = ()
            last_sent = 0.0
            reported_errors = 0
            async for tick in self.ctx.every(0.01):
                if self.viewer is not None and tick % 3 == 0 and self.scene is not None:
                    with self.scene.lock:
                        self.viewer.sync()
                sm = self.arm.safety
                key = (sm.mode, tuple(sm.faults.latched()), self.arm.pendant_state(), sm.last_error)
                now = time.monotonic()
                if key != last_key or now - last_sent >= o.status_interval_s:
                    if now - last_sent >= o.status_interval_s:
                        self.load_pub.put(self.bus_load())
                        if self.bottles_pub is not None:
                            self.bottles_pub.put(self.bottle_state())
                    self.status_pub.put(self.status())
                    last_key, last_sent = key, now
                if self.link.errors != reported_errors:
                    reported_errors = self.link.errors
                    self.log.warning("emulator link errors so far: %d", reported_errors)

    async def stop(self) -> None:
        for closer in (
            getattr(self, "link", None),
            getattr(self, "recorder", None),
            getattr(self, "viewer", None),
        ):
            if closer is not None:
                closer.close()
        if getattr(self, "_scene_key", None):
            scenes.release(self._scene_key)
            self._scene_key = None
        server = getattr(self, "server", None)
        if server is not None:
            await asyncio.to_thread(server.stop)
        if getattr(self, "can_bus", None) is not None:
            self.can_bus.shutdown()  # type: ignore[union-attr]
        for item in (
            getattr(self, "status_pub", None),
            getattr(self, "load_pub", None),
            getattr(self, "bottles_pub", None),
            getattr(self, "pendant_q", None),
            getattr(self, "reset_q", None),
        ):
            if item is not None:
                item.close()
