"""The ``rendered`` skeleton source: what the tracker sees is what the recording carries, frame by frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wamrt.drivers.skeleton.body import BodyRenderer
from wamrt.drivers.skeleton.oni import OniReader
from wamrt.drivers.skeleton.sources.rendered import RenderedOptions, RenderedSource


def test_tracker_sees_the_recorded_frames(tmp_path: Path) -> None:
    path = tmp_path / "user.oni"
    src = RenderedSource(RenderedOptions(seed=3, record=str(path)))
    seen: list[np.ndarray] = []
    update = src.tracker.update

    def spy(depth, t):  # type: ignore[no-untyped-def]
        seen.append(depth.copy())  # the source reuses its buffers: keep a copy
        return update(depth, t)

    src.tracker.update = spy  # type: ignore[method-assign]
    renderer = BodyRenderer(src.camera, seed=3)  # the same seed: the same frames
    frames = []
    for i in range(12):
        frame, events = src.step(i / 30)
        assert frame.source == "rendered" and frame.frame == i + 1 and isinstance(events, list)
        assert set(src.timings) == {"user", "render", "encode", "write", "decode", "track"}
        assert all(v >= 0.0 for v in src.timings.values())
        frames.append(renderer.render(src.synthetic.user.last_truth.joints))
    src.close()
    assert src.frames == 12
    with OniReader(path) as r:
        recorded = [f.data for f in r.frames(r.depth_node)]
    assert len(recorded) == len(seen) == 12
    for a, b, c in zip(recorded, seen, frames, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(b, c)
    assert not all(np.array_equal(seen[0], s) for s in seen[1:])  # fresh frames, not one buffer twice
