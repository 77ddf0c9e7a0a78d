"""``wamrt demo`` runs what exists end to end and reports it."""

from __future__ import annotations

import subprocess
import sys


def test_demo_runs_and_reports() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "wamrt", "demo", "--duration", "1.2"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "live nodes: emulator-arm1, system" in out
    assert "pendant Shift+Activate -> ACTIVE" in out
    assert "safety module: ACTIVE -> IDLE (no position replies" in out  # the heartbeat fault
    assert "NodeState x" in out and "SystemStatus x" in out and "SafetyStatus x" in out
    assert "exit code 0" in out
