"""The synthetic user the long way round: rendered into depth frames, encoded with the recorder's 16zT codec
(and written to an .oni recording when ``record`` is set), decoded again and tracked by the depth hand
tracker, so what reaches the FSM is what the tracker saw, not the user's skeleton. The recording is closed
when the source stops and can be read back (``wamrt oni info``, the ``oni`` source)."""

from __future__ import annotations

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

    def step(self, t: float) -> Step:
        self.synthetic.step(t)  # the user's own gestures are not used: the tracker finds them
        truth = self.synthetic.user.last_truth
        assert truth is not None
        depth = self.renderer.render(truth.joints)  # the exact pose: the sensor's noise is the renderer's
        payload = encode_16zt(depth)
        if self.writer is not None:
            self.writer.write_payload(payload, round(t * 1e6))
        seen = decode_16zt(payload, depth.size).reshape(depth.shape)
        result = self.tracker.update(seen, t)
        self.frames += 1
        return result.frame, result.events

    def observe_tool(self, arm: str, xyz, t: float) -> None:  # type: ignore[no-untyped-def]
        self.synthetic.observe_tool(arm, xyz, t)

    def on_intervention(self, state) -> None:  # type: ignore[no-untyped-def]
        self.synthetic.on_intervention(state)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
