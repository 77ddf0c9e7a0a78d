"""``wamrt demo``: the paper's loop end to end on the emulator (one correction here, five by default)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_demo_learns_a_trajectory_that_knocks_no_bottle(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "wamrt", "demo", "--trials", "1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, (r.stdout, r.stderr[-3000:])
    out = r.stdout
    assert "nominal straight line:   B = 2 (C1, D1)" in out  # measured by the emulator's MuJoCo bottles
    assert "learned, replayed:       B = 0" in out
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["nominal"]["knocked"] == ["C1", "D1"] and report["replay"]["knocked"] == []
    assert report["replay"]["reward"] > report["nominal"]["reward"]
    s = report["samples"][0]
    assert s["knocked"] == [] and 0 < s["cut"] < s["connect"] < 100
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert len(list((tmp_path / "state" / "trajectories").glob("*.json"))) == 4  # run, sample, learned, replay


def test_dual_arm_demo_learns_for_both_arms(tmp_path: Path) -> None:
    """``--dual``: an emulator and a 500 Hz driver per arm; both arms' bottles, one learned pair of paths."""
    r = subprocess.run(
        [sys.executable, "-m", "wamrt", "demo", "--dual", "--trials", "1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert r.returncode == 0, (r.stdout, r.stderr[-3000:])
    assert "nominal straight line:   B = 4 (C1, C2, D1, D2)" in r.stdout  # both arms' bottles, two emulators
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["task"] == "dual" and report["control_period_s"] == 0.002
    assert report["replay"]["knocked"] == [] and report["replay"]["reward"] > report["nominal"]["reward"]
    learned = json.loads((tmp_path / "state" / "trajectories" / f"{report['learned']['id']}.json").read_text())
    assert sorted(learned["arms"]) == ["arm1", "arm2"]
