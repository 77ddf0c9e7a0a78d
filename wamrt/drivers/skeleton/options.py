"""Options of the ``skeleton`` node and of the recorded sources (light: read by config checks without them).

The node's ``source`` table holds the options of its backend (``backend = …``): :class:`OniOptions`,
:class:`JsonlOptions`, or the synthetic user's (:mod:`wamrt.backends.user.options`); ``wamrt config check``
validates it against them (:mod:`wamrt.plugins`).
"""

from __future__ import annotations

from typing import Annotated, Any

import msgspec
from msgspec import Meta

from wamrt.messages import TaskName


class SkeletonOptions(msgspec.Struct, forbid_unknown_fields=True):
    source: dict[str, Any] = {}  # the backend's own options (SyntheticOptions, OniOptions, JsonlOptions, …)
    record: str | None = None  # JSON Lines file to record every published frame and gesture to
    arms_task: TaskName = "single"  # whose arms' tools the source watches


class OniOptions(msgspec.Struct, forbid_unknown_fields=True):
    file: str
    loop: bool = False


class JsonlOptions(msgspec.Struct, forbid_unknown_fields=True):
    file: str
    loop: bool = False
    speed: Annotated[float, Meta(ge=0.01, le=100)] = 1.0  # playback speed: 0.01 (slower) .. 100 (faster)


class McapOptions(msgspec.Struct, forbid_unknown_fields=True):
    """The ``mcap`` source: the skeleton frames and gestures of a ``wamrt bag record`` file (docs/recording.md)."""

    file: str
    loop: bool = False
    speed: Annotated[float, Meta(ge=0.01, le=100)] = 1.0  # playback speed: 0.01 (slower) .. 100 (faster)
