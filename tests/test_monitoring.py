"""Operators monitor a running daemon with the zenoh command line (zenoh-cli) and wamrt's own tools."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import Daemon

from wamrt.cli.codec import decode

# zenoh-cli's console script: beside this interpreter (a venv that is not activated) or on PATH.
_BESIDE = Path(sys.executable).parent / "zenoh"
ZENOH = str(_BESIDE) if _BESIDE.exists() else shutil.which("zenoh")


def _zenoh_subscribe(d: Daemon, decoder: str, wanted: int = 3) -> list[str]:
    """Run ``zenoh subscribe -k 'wamrt/**'`` against the daemon and return its first *wanted* lines."""
    assert ZENOH, "zenoh-cli is a test dependency"
    cmd = [
        ZENOH,
        "--mode",
        "client",
        "--connect",
        d.endpoint,
        "--cfg",
        "scouting/multicast/enabled:false",
        "subscribe",
        "-k",
        "wamrt/**",
        "--decoder",
        decoder,
        "--line",
        "{key} {value}",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        while len(lines) < wanted:
            line = proc.stdout.readline()
            if not line:
                raise AssertionError(f"zenoh-cli exited: {proc.stderr.read() if proc.stderr else ''}")
            lines.append(line.rstrip("\n"))
    finally:
        proc.terminate()
        proc.wait(10)
    return lines


@pytest.mark.parametrize("decoder", ["json", "wamrt"])
def test_zenoh_cli_prints_readable_json(start_daemon, decoder: str) -> None:
    d = start_daemon()
    lines = _zenoh_subscribe(d, decoder)
    by_type = {}
    for line in lines:
        key, _, value = line.partition(" ")
        msg = json.loads(value)
        by_type.setdefault(msg["type"], (key, msg))
    key, state = by_type["NodeState"]
    assert key == "wamrt/test/alive/system/state"
    assert state["node"] == "system" and state["phase"] == "running"
    assert d.stop() == 0


def test_wamrt_decoder_flags_bad_payloads() -> None:
    assert decode("k", b"\xff").startswith("# k: not JSON")
    assert decode("k", b'{"type":"Nope"}') == "# k: not a wamrt message (type 'Nope')"
    assert decode("k", b'{"type":"Ping","seq":"x"}').startswith("# k: invalid wamrt.Ping: Expected `int`")
    assert json.loads(decode("k", b'{"type":"Ping","seq":1}'))["seq"] == 1


def _wamrt(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wamrt", *args], capture_output=True, text=True, timeout=60)


def test_wamrt_echo_and_nodes(start_daemon) -> None:
    d = start_daemon()
    r = _wamrt("echo", "alive/*/state", "--count", "2", "--config", str(d.config))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 2
    key, _, body = lines[0].partition(" ")
    assert key == "wamrt/test/alive/system/state" and json.loads(body)["type"] == "NodeState"

    r = _wamrt("nodes", "--config", str(d.config))
    assert r.returncode == 0, r.stderr
    header, row = r.stdout.strip().splitlines()
    assert header.split()[:4] == ["NODE", "KIND", "PHASE", "ALIVE"]
    assert row.split()[:4] == ["system", "system", "running", "yes"]

    r = _wamrt("nodes", "--json", "--connect", d.endpoint, "--rig", "test")
    (entry,) = json.loads(r.stdout)
    assert entry["node"] == "system" and entry["alive"] and entry["state"]["phase"] == "running"
    assert d.stop() == 0


def test_errors_are_one_line_without_traceback(tmp_path) -> None:
    r = _wamrt("nodes", "--connect", "tcp/127.0.0.1:1")
    assert r.returncode == 2
    assert r.stderr.startswith("wamrt: error: cannot open a zenoh session to the daemon")
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _wamrt("run", "--config", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and r.stderr.strip() == f"{tmp_path / 'missing.toml'}: file not found"


def test_version() -> None:
    from wamrt import __version__

    r = _wamrt("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"wamrt {__version__}"


def test_echo_ndjson_once_and_field(start_daemon) -> None:
    import time

    d = start_daemon()
    before = time.time()
    r = _wamrt("echo", "alive/system/state", "--once", "--json", "--config", str(d.config))
    assert r.returncode == 0, r.stderr
    (line,) = r.stdout.splitlines()  # --once: one message; NDJSON: one object per line, `| jq` ready
    rec = json.loads(line)
    assert rec["key"] == "wamrt/test/alive/system/state" and rec["type"] == "NodeState"
    assert before <= rec["received"] <= time.time() and rec["message"]["node"] == "system"

    r = _wamrt("echo", "alive/system/state", "-n", "2", "--field", "phase", "--config", str(d.config))
    assert r.returncode == 0, r.stderr
    assert [line.split() for line in r.stdout.splitlines()] == [["wamrt/test/alive/system/state", '"running"']] * 2
    r = _wamrt("echo", "alive/system/state", "--once", "--json", "--field", "phase", "--config", str(d.config))
    assert json.loads(r.stdout)["value"] == "running" and json.loads(r.stdout)["field"] == "phase"

    r = _wamrt(
        "echo", "alive/system/state", "--once", "--field", "no.such", "--timeout", "3", "--config", str(d.config)
    )
    assert r.returncode == 1 and r.stdout == ""  # nothing had the field: no line, and said once
    assert r.stderr.count("has no field 'no.such'") == 1 and "Traceback" not in r.stderr
    assert d.stop() == 0


def test_topics_and_hz(start_daemon) -> None:
    d = start_daemon()
    r = _wamrt("topics", "--seconds", "3", "--json", "--config", str(d.config))
    assert r.returncode == 0, r.stderr
    rows = {row["key"]: row for row in json.loads(r.stdout)}
    state = rows["wamrt/test/alive/system/state"]
    assert state["type"] == "NodeState" and state["count"] >= 1 and state["rate_hz"] > 0
    r = _wamrt("topics", "--seconds", "3", "--config", str(d.config))
    assert r.stdout.splitlines()[0].split() == ["KEY", "TYPE", "COUNT", "RATE", "Hz", "BYTES/msg"]

    r = _wamrt("hz", "alive/system/state", "--count", "3", "--seconds", "30", "--json", "--config", str(d.config))
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)["wamrt/test/alive/system/state"]
    assert got["count"] == 3 and got["rate_hz"] > 0 and got["intervals_s"]["min"] <= got["intervals_s"]["max"]
    r = _wamrt("hz", "nothing/here", "--seconds", "1", "--config", str(d.config))
    assert r.returncode == 1 and "nothing published on wamrt/test/nothing/here" in r.stderr
    assert d.stop() == 0


def test_field_paths() -> None:
    from wamrt.cli.monitor import field_of
    from wamrt.messages import NodeState

    msg = NodeState(node="n", kind="k", phase="running", host="h", pid=1)
    assert field_of(msg, "phase") == "running"
    with pytest.raises(KeyError, match="nope"):
        field_of(msg, "phase.nope")
