"""``wamrt demo`` runs what exists end to end and reports it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def test_demo_runs_and_reports(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "wamrt", "demo", "--duration", "1.2", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "live nodes: emulator-arm1, system" in out
    assert "pendant Shift+Activate -> ACTIVE" in out
    assert "safety module: ACTIVE -> IDLE (no position replies" in out  # the heartbeat fault
    assert "NodeState x" in out and "SystemStatus x" in out and "SafetyStatus x" in out
    assert "exit code 0" in out
    assert "bottles knocked B = 2 (C1, D1), path 0.80" in out and "reward R = -2.08" in out
    assert (tmp_path / "nominal_pass.png").stat().st_size > 10_000
