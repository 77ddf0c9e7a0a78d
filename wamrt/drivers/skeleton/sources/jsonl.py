"""Playback of a JSON Lines skeleton recording at its recorded timing (or looping)."""

from __future__ import annotations

import math

import msgspec

from wamrt.drivers.skeleton.jsonl import read_jsonl
from wamrt.drivers.skeleton.options import JsonlOptions
from wamrt.drivers.skeleton.source import SkeletonSource, Step
from wamrt.errors import WamrtError
from wamrt.messages import GestureEvent, SkeletonFrame

# Frames and gestures recorded from the bus arrive on two subscriptions, a little out of order; an item further
# back than this is damage (playback waits for each item's stamp, so one stamped far ahead would stall it).
MAX_STAMP_BACKSTEP_S = 1.0
MAX_RATE_HZ = 1000.0  # the playback rate, from the frames' stamps: frames closer than 1 ms are played 1 ms apart


def _check_stamps(items: list[SkeletonFrame | GestureEvent], last_frame: float, file: str) -> None:
    """Playback plays each item once the clock reaches its stamp, at the frames' rate, until the last item: an item
    stamped far after the items that follow it, or after the last frame, would stall it (a hang, in ``--fast``)."""
    latest = -math.inf
    for n, item in enumerate(items, 1):
        if item.stamp < latest - MAX_STAMP_BACKSTEP_S:
            raise WamrtError(
                f"{file}: item {n} ({type(item).__name__}, stamp {item.stamp!r}) is {latest - item.stamp:.6g} s "
                "before an earlier item: its stamps are damaged or out of order"
            )
        if item.stamp > last_frame + MAX_STAMP_BACKSTEP_S:
            raise WamrtError(
                f"{file}: item {n} ({type(item).__name__}, stamp {item.stamp!r}) is "
                f"{item.stamp - last_frame:.6g} s after the last frame: its stamp is damaged"
            )
        latest = max(latest, item.stamp)


class TimedPlayback(SkeletonSource):
    """Plays ``items`` (frames and gestures) at ``times`` (s from the first, in play order) scaled by ``speed``,
    looping after ``duration`` plus one frame period when ``loop``; each item's ``source`` becomes
    ``source_id``. The recorded sources set those five and call :meth:`start`."""

    items: list[SkeletonFrame | GestureEvent]
    times: list[float]
    duration: float
    rate_hz: float
    source_id: str
    loop: bool = False
    speed: float = 1.0

    def start(self) -> None:
        self._i = 0
        self._offset = 0.0

    def step(self, t: float) -> Step:
        now = t * self.speed - self._offset
        frame, events = None, []
        # Every frame is played (one per step: a late step catches up on the next, nothing is dropped).
        while frame is None and self._i < len(self.items) and self.times[self._i] <= now + 1e-6:
            item = self.items[self._i]
            self._i += 1
            if isinstance(item, GestureEvent):
                events.append(msgspec.structs.replace(item, source=self.source_id))
            else:
                frame = msgspec.structs.replace(item, source=self.source_id)
        if self._i >= len(self.items):
            if self.loop:
                self._i, self._offset = 0, self._offset + self.duration + 1.0 / self.rate_hz
            else:
                self.finished = True
        return frame, events


class JsonlSource(TimedPlayback):
    name = "jsonl"
    Options = JsonlOptions

    def __init__(self, options: JsonlOptions, **_: object) -> None:
        self.items = list(read_jsonl(options.file))
        frames = [i for i in self.items if isinstance(i, SkeletonFrame)]
        if not frames:
            raise WamrtError(f"{options.file}: no skeleton frames")
        _check_stamps(self.items, frames[-1].stamp, options.file)
        self.t0 = frames[0].stamp
        self.duration = frames[-1].stamp - self.t0
        self.rate_hz = min((len(frames) - 1) / self.duration, MAX_RATE_HZ) if self.duration > 0 else 30.0
        self.loop, self.speed = options.loop, options.speed
        self.source_id = f"jsonl:{options.file}"
        self.times = [item.stamp - self.t0 for item in self.items]
        self.start()
