"""Nodes: the unit of work the runtime hosts, and the registry that finds a node class by kind.

A node is configured, started, run and stopped by the runtime (``wamrt.runtime``). It reports progress
with ``ctx.beat()``: the runtime publishes that heartbeat in the node's state and stops petting the
systemd watchdog when a running node stops beating (liveliness alone does not catch a hung loop).
Kinds are found like python-can interfaces: a built-in name, a ``wamrt.nodes`` entry point, or
``package.module:Class``.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import msgspec

from wamrt import keys
from wamrt.errors import WamrtError

if TYPE_CHECKING:
    from wamrt.bus import Bus
    from wamrt.config import Config, NodeConfig
    from wamrt.messages import NodeState

BUILTIN_KINDS: dict[str, str] = {
    "system": "wamrt.nodes.system:SystemNode",
    "emulator": "wamrt.backends.emulator.node:EmulatorNode",
    "wam": "wamrt.drivers.wam.node:WamNode",
    "intervention": "wamrt.intervention.node:InterventionNode",
    "trajectories": "wamrt.trajectories.node:TrajectoriesNode",
    "skeleton": "wamrt.drivers.skeleton.node:SkeletonNode",
    "learner": "wamrt.learning.node:LearnerNode",
}


class NodeKindError(WamrtError):
    """A node kind that cannot be found or is not a Node."""


class NoOptions(msgspec.Struct, forbid_unknown_fields=True):
    """Options of a node kind that takes none."""


class NodeContext:
    """What a node gets from the runtime: its name, the bus, its options, a logger, its heartbeat."""

    def __init__(self, cfg: NodeConfig, config: Config, bus: Bus, options: msgspec.Struct) -> None:
        self.cfg = cfg
        self.config = config
        self.name = cfg.name
        self.rig = config.rig
        self.bus = bus
        self.options = options
        self.log = logging.getLogger(f"wamrt.node.{cfg.name}")
        self.beats = 0
        self.last_beat = time.monotonic()
        self.status = ""  # one line the node keeps current; shown in its NodeState and by `wamrt nodes`
        self._beat_lock = threading.Lock()
        # The states of all nodes of this process (the runtime fills this in).
        self.node_states: Callable[[], list[NodeState]] = list

    def key(self, rel: str) -> str:
        """A key of this rig: ``ctx.key("skeleton/frame")`` is ``wamrt/{rig}/skeleton/frame``."""
        return keys.expand(self.rig, rel)

    def beat(self) -> None:
        """Report progress; safe to call from any thread (e.g. a control loop)."""
        now = time.monotonic()
        with self._beat_lock:
            self.beats += 1
            self.last_beat = now

    def beat_age(self) -> float:
        return time.monotonic() - self.last_beat

    @property
    def state_dir(self) -> Path:
        return self.config.runtime.resolved_state_dir() / self.name

    async def every(self, period: float, catch_up: int = 0) -> AsyncIterator[int]:
        """Tick every *period* seconds (absolute schedule), beating each tick. A tick that overran is followed
        at once by up to *catch_up* late ones (a 30 Hz source keeps its rate through one slow frame); beyond
        that the missed ticks are skipped rather than burst."""
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        n = 0
        while True:
            self.beat()
            yield n
            n += 1
            deadline += period
            now = loop.time()
            if deadline < now - catch_up * period:  # overran by more than the catch-up allows: skip
                deadline = now
            await asyncio.sleep(max(deadline - now, 0.0))


class Node(ABC):
    """Base of every node kind. Override ``run``; ``configure``, ``start`` and ``stop`` as needed."""

    kind: ClassVar[str] = ""
    Options: ClassVar[type[msgspec.Struct]] = NoOptions
    backends: ClassVar[tuple[str, ...]] = ()  # allowed values of the config's `backend`, if any

    def __init__(self, ctx: NodeContext) -> None:
        self.ctx = ctx
        self.log = ctx.log

    @classmethod
    def check_config(cls, node: NodeConfig, config: Config) -> list[str]:
        """Cross-section checks (e.g. the arm this node drives exists); paths relative to the node."""
        return []

    async def configure(self) -> None:
        """Validate and acquire resources (open devices, files). Runs before ``start``."""

    async def start(self) -> None:
        """Declare publishers, subscribers and queryables; after this the node is running."""

    @abstractmethod
    async def run(self) -> None:
        """The node's work, until cancelled. Call ``self.ctx.beat()`` as it makes progress."""

    async def stop(self) -> None:
        """Release what ``configure``/``start`` acquired; bounded by the node's ``stop_timeout_s``."""


def node_class(kind: str) -> type[Node]:
    """The Node class for a kind: built-in name, ``wamrt.nodes`` entry point, or ``module:Class``."""
    target = BUILTIN_KINDS.get(kind)
    if target is None:
        for ep in entry_points(group="wamrt.nodes"):
            if ep.name == kind:
                target = ep.value
                break
    if target is None:
        if ":" not in kind:
            known = ", ".join(sorted(BUILTIN_KINDS))
            raise NodeKindError(f"unknown node kind {kind!r} (built-in: {known}; or give module:Class)")
        target = kind
    module_name, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as err:
        raise NodeKindError(f"cannot load node kind {kind!r} from {target}: {err}") from None
    if not (isinstance(obj, type) and issubclass(obj, Node)):
        raise NodeKindError(f"{target} is not a wamrt Node class")
    return obj
