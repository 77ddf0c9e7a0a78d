"""The synthetic user the long way round: rendered into depth frames, encoded with the recorder's 16zT codec
(and written to an .oni recording when ``record`` is set), decoded again and tracked by the depth hand
tracker, so what reaches the FSM is what the tracker saw, not the user's skeleton. The recording is closed
when the source stops and can be read back (``wamrt oni info``, the ``oni`` source).

Per frame (``wamrt bench oni`` measures it): render, encode, decode, track, one after the other on the
calling thread. The rendered and the decoded frame go to two buffers kept between frames (a fresh 600 kB
array costs ~150 page faults); the tracker sees the decoded one, which is what the codec carried.
"""

from __future__ import annotations

import time

import numpy as np

from wamrt.drivers.skeleton.body import BodyRenderer
from wamrt.drivers.skeleton.camera import DepthCamera
from wamrt.drivers.skeleton.oni import OniWriter, decode_16zt, encode_16zt
from wamrt.drivers.skeleton.source import SkeletonSource, Step
from wamrt.drivers.skeleton.sources.synthetic import SyntheticOptions, SyntheticSource
from wamrt.drivers.skeleton.tracker import HandTracker


class RenderedOptions(SyntheticOptions, forbid_unknown_fields=True):
    record: str | None = None  # write the rendered frames to this .oni (16zT), closed when the source stops


class RenderedSource(SkeletonSource):
    name = "rendered"
    live = True
    Options = RenderedOptions

    def __init__(self, options: RenderedOptions, **_: object) -> None:
        user = SyntheticOptions(options.task, options.skill, options.seed, options.rate_hz, options.watch_first)
        self.synthetic = SyntheticSource(user)
        self.rate_hz = options.rate_hz
        self.camera = DepthCamera()
        self.renderer = BodyRenderer(self.camera, seed=options.seed)
        self.tracker = HandTracker(self.camera, source="rendered")
        self.writer = OniWriter(options.record, self.camera, fps=int(options.rate_hz)) if options.record else None
        self.frames = 0
        shape = (self.camera.height, self.camera.width)
        self._rendered = np.empty(shape, dtype=np.uint16)
        self._seen = np.empty(shape, dtype=np.uint16)
        self.timings: dict[str, float] = {}  # the last frame's stages [s]: user, render, encode, write, decode, track

    def step(self, t: float) -> Step:
        t0 = time.perf_counter()
        self.synthetic.step(t)  # the user's own gestures are not used: the tracker finds them
        truth = self.synthetic.user.last_truth
        assert truth is not None
        t1 = time.perf_counter()
        depth = self.renderer.render(truth.joints, out=self._rendered)  # the exact pose: the sensor adds noise
        t2 = time.perf_counter()
        payload = encode_16zt(depth)
        t3 = time.perf_counter()
        if self.writer is not None:
            self.writer.write_payload(payload, round(t * 1e6))
        t4 = time.perf_counter()
        seen = decode_16zt(payload, depth.size, out=self._seen.reshape(-1)).reshape(depth.shape)
        t5 = time.perf_counter()
        result = self.tracker.update(seen, t)
        t6 = time.perf_counter()
        self.frames += 1
        self.timings = {"user": t1 - t0, "render": t2 - t1, "encode": t3 - t2, "write": t4 - t3, "decode": t5 - t4,
                        "track": t6 - t5}  # fmt: skip
        return result.frame, result.events

    def observe_tool(self, arm: str, xyz, t: float) -> None:  # type: ignore[no-untyped-def]
        self.synthetic.observe_tool(arm, xyz, t)

    def on_intervention(self, state) -> None:  # type: ignore[no-untyped-def]
        self.synthetic.on_intervention(state)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
