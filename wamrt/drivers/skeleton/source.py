"""The one narrow interface every skeleton source implements, and how a source is found by name.

Like python-can's ``BusABC`` and its interfaces: :class:`SkeletonSource` is the whole contract; each backend
is a small module in :mod:`wamrt.drivers.skeleton.sources`, selected by the node's ``backend`` (``synthetic``,
``oni``, ``jsonl``, ``rendered``) or by ``module:Class`` for one of your own.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from typing import Any

from wamrt.errors import WamrtError
from wamrt.messages import GestureEvent, InterventionState, SkeletonFrame

Step = tuple[SkeletonFrame | None, list[GestureEvent]]

SOURCES: dict[str, str] = {
    "synthetic": "wamrt.backends.user.synthetic_source:SyntheticSource",
    "oni": "wamrt.drivers.skeleton.sources.oni:OniSource",
    "jsonl": "wamrt.drivers.skeleton.sources.jsonl:JsonlSource",
    "rendered": "wamrt.backends.user.rendered_source:RenderedSource",
}


class SkeletonSource(ABC):
    """Frames of one user. The node calls :meth:`step` at :attr:`rate_hz` with its clock (seconds since the
    source started); a source that has nothing new returns ``(None, [])``; ``finished`` ends a recording."""

    rate_hz: float = 30.0
    live: bool = False  # frames happen now (stamped with the wall clock), not replayed from a recording
    finished: bool = False
    name: str = "source"

    @abstractmethod
    def step(self, t: float) -> Step: ...

    def observe_tool(self, arm: str, xyz: Any, t: float) -> None:
        """Where *arm*'s tool is (robot frame): a synthetic user watches it; recordings ignore it."""

    def on_intervention(self, state: InterventionState) -> None:
        """The intervention FSM's state: a synthetic user starts a new trial when a new run begins."""

    def close(self) -> None:
        """Release files and devices."""


def source_class(backend: str) -> type[SkeletonSource]:
    target = SOURCES.get(backend, backend)
    module, _, attr = target.partition(":")
    if not attr:
        raise WamrtError(f"unknown skeleton source {backend!r} (built in: {', '.join(SOURCES)}; or module:Class)")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as err:
        raise WamrtError(f"skeleton source {backend!r}: cannot load {target} ({err})") from err
    if not (isinstance(cls, type) and issubclass(cls, SkeletonSource)):
        raise WamrtError(f"skeleton source {backend!r}: {target} is not a SkeletonSource")
    return cls
