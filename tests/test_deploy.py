"""The shipped deployment files: systemd units verify cleanly (systemd-analyze prints nothing)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_units_verify_without_any_output() -> None:
    r = subprocess.run(["bash", str(REPO / ".ci" / "verify-units")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_unit_verification_catches_a_typo(tmp_path: Path) -> None:
    unit = (REPO / "deploy" / "wamrt.service").read_text().replace("Type=notify", "Type=notifyy")
    (tmp_path / "deploy").mkdir()
    (tmp_path / "deploy" / "wamrt.service").write_text(unit)
    (tmp_path / ".ci").mkdir()
    shutil.copy(REPO / ".ci" / "verify-units", tmp_path / ".ci" / "verify-units")
    r = subprocess.run(
        ["bash", str(tmp_path / ".ci" / "verify-units")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert r.returncode != 0
    assert "notifyy" in r.stdout + r.stderr


def test_unit_has_what_the_daemon_relies_on() -> None:
    unit = (REPO / "deploy" / "wamrt.service").read_text()
    for line in (
        "Type=notify",
        "Restart=on-failure",
        "NoNewPrivileges=yes",
        "ProtectSystem=strict",
        "StateDirectory=wamrt",
        "RuntimeDirectory=wamrt",
        "LimitRTPRIO=",
    ):
        assert line in unit, line
    assert "AF_CAN" in unit and "WatchdogSec=" in unit
