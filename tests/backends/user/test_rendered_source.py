"""The ``rendered`` skeleton source: what the tracker sees is what the recording carries, frame by frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wamrt.backends.user.body import BodyRenderer
from wamrt.backends.user.rendered_source import RenderedOptions, RenderedSource
from wamrt.drivers.skeleton.oni import OniReader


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
        assert {"user", "render", "track"} <= set(src.timings)
        assert all(v >= 0.0 for v in src.timings.values())
        frames.append(renderer.render(src.synthetic.user.last_truth.joints))
    src.flush()  # the codec's worker has written every frame
    assert set(src.timings) == {"user", "render", "encode", "write", "decode", "track"}
    src.close()
    assert src.frames == 12
    with OniReader(path) as r:
        recorded = [f.data for f in r.frames(r.depth_node)]
    assert len(recorded) == len(seen) == 12
    for a, b, c in zip(recorded, seen, frames, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(b, c)
    assert not all(np.array_equal(seen[0], s) for s in seen[1:])  # fresh frames, not one buffer twice


def test_a_broken_codec_round_trip_is_raised_not_hidden(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import pytest

    from wamrt.backends.user import rendered_source as rendered
    from wamrt.errors import WamrtError

    def corrupt(payload, count, out=None):  # type: ignore[no-untyped-def]
        out[:] = 7
        return out

    monkeypatch.setattr(rendered, "decode_16zt", corrupt)
    src = RenderedSource(RenderedOptions(seed=3, verify_every=1))
    src.step(0.0)
    with pytest.raises(WamrtError, match="16zT round trip changed frame 0"):
        src.flush()
    with pytest.raises(WamrtError, match="round trip"):
        src.step(1 / 30)  # the next frame says it too: the source does not carry on silently
    with pytest.raises(WamrtError):
        src.close()
