"""``wamrt bench oni``'s document: host record, codec figures beside the previous implementation, the
rendered source's per-frame and per-stage times; and the entry point in the shape ``wamrt bench`` calls."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wamrt.bench import oni


def test_bench_reports_the_rendered_step_and_the_host(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = oni.run(out=str(tmp_path / "oni.json"), frames=2, rounds=1, synthetic_frames=2, step_frames=4)
    assert json.loads((tmp_path / "oni.json").read_text()) == doc
    assert capsys.readouterr().out.startswith("host: ")
    assert {"cpu_model", "usable_cpus", "load_average_1_5_15", "pinned_cpu"} <= set(doc["host"])
    for kind in ("decode_16zt", "encode_16zt"):
        for r in doc[kind].values():
            assert r["ms_per_frame"] > 0 and r["legacy_ms_per_frame"] > 0
            assert r["speedup"] == pytest.approx(r["legacy_ms_per_frame"] / r["ms_per_frame"])
    step = doc["rendered_step"]
    assert step["frames"] == 4 and step["record"] is True and step["frames_per_s"] > 0
    assert step["ms_per_frame"]["p50"] <= step["ms_per_frame"]["p99"]
    assert set(step["stages_ms"]) == {"user", "render", "encode", "write", "decode", "track"}
    own = ("user", "render", "track")  # the step's own stages; the codec's run on the source's worker thread
    assert sum(step["stages_ms"][k]["mean"] for k in own) <= step["ms_per_frame"]["mean"]
    assert {"step_met", "step_aim_met"} <= set(doc["targets"])


def test_main_takes_what_wamrt_bench_passes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    monkeypatch.setattr(oni, "run", lambda **kw: calls.append(kw))
    assert oni.main(out=str(tmp_path / "a.json"), count=3) == 0
    assert oni.main(out=str(tmp_path / "b.json"), count=3, seconds=0.5) == 0
    assert oni.main(out=str(tmp_path / "c.json")) == 0
    assert calls == [
        {"out": str(tmp_path / "a.json"), "frames": 3, "step_frames": 240},
        {"out": str(tmp_path / "b.json"), "frames": 3, "step_frames": 15},
        {"out": str(tmp_path / "c.json"), "frames": 120, "step_frames": 240},
    ]
