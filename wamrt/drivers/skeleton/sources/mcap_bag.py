"""Playback of the skeleton frames and gestures of an MCAP recording (``wamrt bag record``), at their timing.

The source reads every :class:`SkeletonFrame` and :class:`GestureEvent` of the recording, whatever their keys
(the channels whose schema is ``wamrt.SkeletonFrame`` or ``wamrt.GestureEvent``), and plays them in the order
and at the spacing they were received when recorded (their log time), divided by ``speed``; the messages keep
their own stamps, as the ``jsonl`` source's do. A crashed recording plays up to its last complete chunk (a
warning says so); a message that does not decode is skipped and counted. This module is light on import (the
MCAP reader is imported when a source opens); its options (``McapOptions``) live with the other sources'.
"""

from __future__ import annotations

import logging

from wamrt.drivers.skeleton.options import McapOptions
from wamrt.drivers.skeleton.sources.jsonl import MAX_RATE_HZ, TimedPlayback
from wamrt.errors import WamrtError
from wamrt.messages import GestureEvent, SkeletonFrame, type_name

log = logging.getLogger("wamrt.skeleton")
_WANTED = {type_name(SkeletonFrame), type_name(GestureEvent)}


class McapSource(TimedPlayback):
    name = "mcap"
    Options = McapOptions

    def __init__(self, options: McapOptions, **_: object) -> None:
        from wamrt.bag import BagReader, MessageCheck

        reader = BagReader(options.file)
        check = MessageCheck()
        timed: list[tuple[int, SkeletonFrame | GestureEvent]] = []
        bad = 0
        for m in reader.messages():
            if m.type_name not in _WANTED:
                continue
            try:
                msg = check.decode(m)
            except ValueError as err:
                if bad == 0:
                    log.warning("%s: skipped a message on %s: %s (more are only counted)", options.file, m.topic, err)
                bad += 1
                continue
            assert isinstance(msg, SkeletonFrame | GestureEvent)
            timed.append((m.log_time, msg))
        if bad:
            log.warning("%s: %d message(s) skipped that are not valid skeleton messages", options.file, bad)
        if not reader.complete:
            log.warning("%s is incomplete: playing up to its last complete chunk (%s)", options.file, reader.problem)
        timed.sort(key=lambda item: item[0])  # stable: messages received together keep their order
        frames = [t for t, item in timed if isinstance(item, SkeletonFrame)]
        if not frames:
            raise WamrtError(f"{options.file}: no skeleton frames")
        self.t0 = timed[0][0] / 1e9
        self.times = [t / 1e9 - self.t0 for t, _ in timed]
        self.items = [item for _, item in timed]
        self.duration = self.times[-1]
        span = (frames[-1] - frames[0]) / 1e9
        self.rate_hz = min((len(frames) - 1) / span, MAX_RATE_HZ) if span > 0 else 30.0
        self.loop, self.speed = options.loop, options.speed
        self.source_id = f"mcap:{options.file}"
        self.skipped = bad
        self.start()
