"""The ``skeleton`` node: a skeleton source (backend ``synthetic``, ``oni``, ``jsonl``, ``rendered``) on the bus.

It steps its source at the source's rate, publishes :class:`SkeletonFrame` on ``wamrt/{rig}/skeleton/frame``
and :class:`GestureEvent` on ``…/skeleton/gesture``, tells the source where the arms' tools are (from
``…/arm/{arm}/state``: a synthetic user watches the robot) and what the intervention FSM does, and can record
what it publishes as JSON Lines (``record``). A source that raises on one frame (a corrupt recording, a
tracker bug) is reported and the node carries on with the next; one that fails to open fails the node with
the reason, and the runtime's restart policy applies.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import msgspec

from wamrt import keys
from wamrt.drivers.skeleton.jsonl import JsonlRecorder
from wamrt.drivers.skeleton.source import SkeletonSource, source_class
from wamrt.errors import WamrtError
from wamrt.logs import RateLimitedLog
from wamrt.messages import ArmState, GestureEvent, InterventionState, SkeletonFrame
from wamrt.node import Node
from wamrt.task import task


class SkeletonOptions(msgspec.Struct, forbid_unknown_fields=True):
    source: dict[str, Any] = {}  # the backend's own options (SyntheticOptions, OniOptions, JsonlOptions, …)
    record: str | None = None  # JSON Lines file to record every published frame and gesture to
    arms_task: str = "single"  # whose arms' tools the source watches


def open_source(backend: str, options: dict[str, Any]) -> SkeletonSource:
    cls = source_class(backend)
    opts_type = getattr(cls, "Options", None)
    try:
        opts = msgspec.convert(options, opts_type) if opts_type is not None else None
    except msgspec.ValidationError as err:
        raise WamrtError(f"skeleton source {backend!r}: {err}") from None
    return cls(opts)  # type: ignore[call-arg]


class SkeletonNode(Node):
    kind = "skeleton"
    Options = SkeletonOptions

    async def configure(self) -> None:
        o: SkeletonOptions = self.ctx.options  # type: ignore[assignment]
        backend = self.ctx.cfg.backend or "synthetic"
        self.source = await asyncio.to_thread(open_source, backend, o.source)
        self.recorder = JsonlRecorder(o.record) if o.record else None
        self.errors = RateLimitedLog(self.log, 5.0)
        self.published = 0

    async def start(self) -> None:
        o: SkeletonOptions = self.ctx.options  # type: ignore[assignment]
        rig, bus = self.ctx.rig, self.ctx.bus
        self.frames_pub = bus.publisher(keys.skeleton(rig, "frame"), SkeletonFrame)
        self.gestures_pub = bus.publisher(keys.skeleton(rig, "gesture"), GestureEvent)
        self.arm_states = {a.arm: bus.subscribe(keys.arm(rig, a.arm, "state"), ArmState, maxsize=2)
                           for a in task(o.arms_task).arms}  # fmt: skip
        self.fsm_states = bus.subscribe(keys.intervention(rig), InterventionState, maxsize=8)

    def _publish(self, frame: SkeletonFrame | None, events: list[GestureEvent]) -> None:
        for item in ([frame] if frame is not None else []) + list(events):
            (self.frames_pub if isinstance(item, SkeletonFrame) else self.gestures_pub).put(item)  # type: ignore[arg-type]
            if self.recorder is not None:
                self.recorder.write(item)
            self.published += 1

    async def run(self) -> None:
        t0 = time.monotonic()
        async for _ in self.ctx.every(1.0 / self.source.rate_hz, catch_up=1):  # a slow frame is made up for
            t = time.monotonic() - t0
            for r in self.fsm_states.drain():
                if r.msg is not None:
                    self.source.on_intervention(r.msg)
            for arm, sub in self.arm_states.items():
                r = sub.latest()
                if r is not None and r.msg is not None and r.msg.tool:
                    self.source.observe_tool(arm, r.msg.tool, t)
            try:
                frame, events = await asyncio.to_thread(self.source.step, t)
            except Exception as err:  # one bad frame must not end the stream
                self.errors.warning(type(err).__name__, f"skeleton source failed on a frame: {err!r}")
                continue
            if frame is not None and self.source.live:
                frame = msgspec.structs.replace(frame, stamp=time.time())
            self._publish(frame, events)
            if self.source.finished:
                self.log.info("skeleton source finished after %d messages", self.published)
                return

    async def stop(self) -> None:
        for item in ("frames_pub", "gestures_pub", "fsm_states"):
            if getattr(self, item, None) is not None:
                getattr(self, item).close()
        for sub in getattr(self, "arm_states", {}).values():
            sub.close()
        if getattr(self, "source", None) is not None:
            self.source.close()
        if getattr(self, "recorder", None) is not None:
            path = self.recorder.close()
            self.log.info("recorded %d messages to %s", self.recorder.count, path)
