"""``wamrt bench oni``: 16zT depth decoding speed, 640×480 frames, one core (target ≥ 60 frames/s), and
the encoder's (what the ``rendered`` skeleton source and the .oni writer spend per frame; no target).

Sources: the depth frames of the two shared real recordings (openni.md §2; directory from
``WAMRT_ONI_SAMPLES``, default ``/work/shared/data/oni``; skipped if absent) and frames produced by
:class:`~wamrt.drivers.skeleton.oni.OniWriter` from a synthetic scene with Kinect-like depth quantisation.
Each round decodes *frames* payloads (cycling through the source's frames); the figure is the median
frames/s over the rounds. The process is pinned to one CPU while it measures (where the OS allows it).
"""

from __future__ import annotations

import contextlib
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from wamrt.drivers.skeleton.camera import DepthCamera
from wamrt.drivers.skeleton.oni import OniReader, OniWriter
from wamrt.drivers.skeleton.oni.codecs import decode_16zt, encode_16zt
from wamrt.errors import WamrtError

from .common import version_of, write_json

TARGET_FPS = 60.0
SAMPLES = ("kinect_3dj_test.oni", "primesense_sample.oni")


def samples_dir() -> Path:
    return Path(os.environ.get("WAMRT_ONI_SAMPLES", "/work/shared/data/oni"))


def synthetic_depth(k: int, camera: DepthCamera | None = None, seed: int = 0) -> np.ndarray:
    """A plausible depth frame (uint16 mm): wall and floor, a user with two forearms raised, sensor noise,
    Kinect-like quantisation (disparity steps of 1/8 px), holes at depth edges and out of range."""
    rng = np.random.default_rng(seed + k)
    camera = camera or DepthCamera()
    h, w = camera.height, camera.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = np.full((h, w), 3200.0) - 4.0 * (u - w / 2) * 0.3  # slanted wall
    floor = v > 0.62 * h
    z[floor] = np.minimum(z[floor], 1400.0 + 90000.0 / (v[floor] - 0.6 * h))
    cx = w / 2 + 40 * np.sin(k / 10)
    body = ((u - cx) / 70) ** 2 + ((v - 0.55 * h) / 150) ** 2 < 1
    head = ((u - cx) / 30) ** 2 + ((v - 0.2 * h) / 36) ** 2 < 1
    z[body | head] = 1800.0 + 40 * np.cos(u[body | head] / 15)
    for side in (-1, 1):
        hx, hy = cx + side * (110 + 10 * np.sin(k / 7)), 0.45 * h
        arm = ((u - hx) / 22) ** 2 + ((v - hy) / 60) ** 2 < 1
        z[arm] = 1450.0 + 2.0 * (v[arm] - hy)
    z += rng.normal(0, 1.5, z.shape) * (z / 1000) ** 2
    disparity = np.round(575.8 * 75.0 * 8 / z)  # f·b·8 / z, in 1/8 px
    depth = 575.8 * 75.0 * 8 / disparity
    edges = np.abs(np.diff(depth, axis=1, prepend=depth[:, :1])) > 150
    shadow = np.roll(edges, 6, axis=1) & (rng.random(z.shape) < 0.8)
    depth[edges | shadow | (depth > 4500) | (rng.random(z.shape) < 0.01)] = 0
    return depth.astype(np.uint16)


def _payloads(path: Path) -> list[bytes]:
    with OniReader(path) as r:
        node = r.depth_node
        if node.codec != "16zT":
            return []
        return [bytes(f.data) for f in r.frames(node, decode=False)]


def _writer_payloads(count: int, tmp: Path) -> list[bytes]:
    cam = DepthCamera()
    path = tmp / "synthetic.oni"
    with OniWriter(path, cam, codec="16zT") as w:
        for k in range(count):
            w.write_depth(synthetic_depth(k, cam))
    return _payloads(path)


@contextlib.contextmanager
def _one_core() -> Iterator[int | None]:
    """Pin this process to one CPU (the one it runs on) for the measurement."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    before = os.sched_getaffinity(0)
    cpu = min(before)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, before)


def _measure(payloads: list[bytes], frames: int, rounds: int) -> dict[str, Any]:
    pixels = 640 * 480
    for p in payloads[:2]:
        decode_16zt(p, pixels)  # warm-up
    fps = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for i in range(frames):
            decode_16zt(payloads[i % len(payloads)], pixels)
        fps.append(frames / (time.perf_counter() - t0))
    return {
        "frames_per_s": statistics.median(fps),
        "ms_per_frame": 1e3 / statistics.median(fps),
        "rounds_frames_per_s": fps,
        "distinct_frames": len(payloads),
        "mean_payload_bytes": sum(map(len, payloads)) / len(payloads),
    }


def _measure_encode(frames_: list[np.ndarray], frames: int, rounds: int) -> dict[str, Any]:
    encode_16zt(frames_[0])  # warm-up
    fps = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for i in range(frames):
            encode_16zt(frames_[i % len(frames_)])
        fps.append(frames / (time.perf_counter() - t0))
    return {"frames_per_s": statistics.median(fps), "ms_per_frame": 1e3 / statistics.median(fps),
            "rounds_frames_per_s": fps}  # fmt: skip


def run(
    out: str = "bench/results/oni.json", frames: int = 120, rounds: int = 5, synthetic_frames: int = 30
) -> dict[str, Any]:
    """Decode *frames* frames per round, *rounds* rounds, per source; print, write JSON to *out*, return it."""
    if frames < 1 or rounds < 1 or synthetic_frames < 1:
        raise WamrtError("bench oni needs frames, rounds and synthetic_frames >= 1")
    print(f"wamrt bench oni: 16zT decoding of 640x480 depth frames, one core, median of {rounds} rounds")
    sources: dict[str, list[bytes]] = {}
    skipped: dict[str, str] = {}
    for name in SAMPLES:
        path = samples_dir() / name
        if not path.exists():
            skipped[name] = f"not found at {path}"
            continue
        payloads = _payloads(path)
        if payloads:
            sources[name] = payloads
        else:
            skipped[name] = "depth is not 16zT"
    with tempfile.TemporaryDirectory(prefix="wamrt-bench-oni-") as tmp:
        sources["writer_synthetic"] = _writer_payloads(synthetic_frames, Path(tmp))
    results: dict[str, Any] = {}
    encoded: dict[str, Any] = {}
    with _one_core() as cpu:
        for name, payloads in sources.items():
            results[name] = _measure(payloads, frames, rounds)
            r = results[name]
            print(
                f"  {name:<24} {r['frames_per_s']:7.1f} frames/s ({r['ms_per_frame']:.2f} ms/frame, "
                f"{r['distinct_frames']} frames of {r['mean_payload_bytes'] / 1e3:.1f} kB)"
            )
        print("  encoding (16zT, the same frames):")
        for name, payloads in sources.items():
            arrays = [decode_16zt(p, 640 * 480) for p in payloads[:10]]
            encoded[name] = e = _measure_encode(arrays, max(1, frames // 4), rounds)
            print(f"  {name:<24} {e['frames_per_s']:7.1f} frames/s ({e['ms_per_frame']:.2f} ms/frame)")
    for name, why in skipped.items():
        print(f"  {name:<24} skipped: {why}")
    worst = min(r["frames_per_s"] for r in results.values())
    doc: dict[str, Any] = {
        "benchmark": "oni",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "wamrt": version_of("wamrt"),
            "cpus": os.cpu_count(),
            "pinned_cpu": cpu,
            "platform": platform.platform(),
        },
        "params": {
            "frames_per_round": frames,
            "rounds": rounds,
            "synthetic_frames": synthetic_frames,
            "resolution": [640, 480],
            "codec": "16zT",
        },
        "decode_16zt": results,
        "encode_16zt": encoded,
        "skipped": skipped,
        "targets": {"frames_per_s_at_least": TARGET_FPS, "met": worst >= TARGET_FPS},
    }
    print(f"  target >= {TARGET_FPS:.0f} frames/s on every source: {'met' if worst >= TARGET_FPS else 'MISSED'}")
    print(f"wrote {write_json(doc, out)}")
    return doc


def main(count: int = 120, seconds: float = 0.0, out: str = "bench/results/oni.json") -> int:
    """Entry point in the shape ``wamrt bench`` calls (*count* = frames per round; *seconds* unused)."""
    run(out=out, frames=count)
    return 0
