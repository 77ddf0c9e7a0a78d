"""The ``system`` node: what this process runs, on ``wamrt/{rig}/system/status`` (published, queryable)."""

from __future__ import annotations

import asyncio
import os
import socket
import time

import msgspec

from wamrt import __version__, keys
from wamrt.bus import Request
from wamrt.config import Positive
from wamrt.messages import SystemStatus
from wamrt.node import Node


class SystemOptions(msgspec.Struct, forbid_unknown_fields=True):
    interval_s: Positive = 1.0  # seconds between SystemStatus publications


class SystemNode(Node):
    """Publishes the process's :class:`SystemStatus` every ``interval_s`` and answers it on request."""

    kind = "system"
    Options = SystemOptions

    async def start(self) -> None:
        key = keys.system_status(self.ctx.rig)
        self._pub = self.ctx.bus.publisher(key, SystemStatus)
        self._queryable = self.ctx.bus.queryable(key)
        self._t0 = time.monotonic()

    def status(self) -> SystemStatus:
        bus = self.ctx.bus
        return SystemStatus(
            rig=self.ctx.rig,
            host=socket.gethostname(),
            pid=os.getpid(),
            version=__version__,
            uptime_s=round(time.monotonic() - self._t0, 3),
            nodes=self.ctx.node_states(),
            published=bus.published,
            subscriptions=bus.stats(),
            queryables=bus.queryable_stats(),
            stamp=time.time(),
        )

    async def _answer(self, req: Request[None]) -> SystemStatus:
        return self.status()

    async def run(self) -> None:
        options: SystemOptions = self.ctx.options  # type: ignore[assignment]
        async with asyncio.TaskGroup() as tg:
            tg.create_task(self._queryable.serve(self._answer))
            async for _ in self.ctx.every(options.interval_s):
                self._pub.put(self.status())

    async def stop(self) -> None:
        for item in (getattr(self, "_pub", None), getattr(self, "_queryable", None)):
            if item is not None:
                item.close()
