"""Recorded skeleton streams: JSON Lines of :class:`SkeletonFrame` and :class:`GestureEvent`, one per line.

A recording is written to ``<name>.part`` line by line (flushed, fsync'ed every second) and renamed to its
name when it is closed: a finished recording appears whole, and after a crash the ``.part`` file holds every
complete line written (a reader skips a truncated last line and says so).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec

from wamrt.errors import WamrtError
from wamrt.files import fsync_dir
from wamrt.messages import GestureEvent, SkeletonFrame

log = logging.getLogger("wamrt.skeleton")
Item = SkeletonFrame | GestureEvent
_decoder = msgspec.json.Decoder(Item)
_encoder = msgspec.json.Encoder()


class JsonlError(WamrtError):
    pass


class JsonlRecorder:
    def __init__(self, path: str | os.PathLike[str], sync_every_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.part = self.path.with_name(self.path.name + ".part")
        self._f = self.part.open("wb")
        self._sync_every = sync_every_s
        self._synced = time.monotonic()
        self.count = 0

    def write(self, item: Item) -> None:
        self._f.write(_encoder.encode(item) + b"\n")
        self._f.flush()
        self.count += 1
        if time.monotonic() - self._synced >= self._sync_every:
            os.fsync(self._f.fileno())
            self._synced = time.monotonic()

    def close(self) -> Path:
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            os.replace(self.part, self.path)
            fsync_dir(self.path.parent)
        return self.path

    def __enter__(self) -> JsonlRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_jsonl(path: str | os.PathLike[str]) -> Iterator[Item]:
    """The items of a recording; a bad line names its number; a truncated last line is skipped."""
    p = Path(path)
    try:
        lines = p.read_bytes().split(b"\n")
    except OSError as err:
        raise JsonlError(f"{p}: {err.strerror or err}") from None
    if lines and lines[-1] == b"":
        lines.pop()
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            yield _decoder.decode(line)
        except (msgspec.DecodeError, msgspec.ValidationError) as err:
            if n == len(lines) and not line.endswith(b"}"):
                log.warning("%s: line %d is truncated (an interrupted recording); skipped", p, n)
                return
            raise JsonlError(f"{p}: line {n}: {err}") from None
