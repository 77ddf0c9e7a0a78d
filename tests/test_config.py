"""The TOML configuration: defaults, files, and errors that name the field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from wamrt.config import Config, load_config, parse_config, semantic_errors
from wamrt.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def test_defaults_need_no_file() -> None:
    cfg = load_config(None)
    assert cfg.rig == "lab"
    assert [(n.name, n.kind) for n in cfg.nodes] == [("system", "system")]
    assert cfg.nodes[0].restart.policy == "on-failure"


def test_file_overrides_only_what_it_says(tmp_path: Path) -> None:
    f = tmp_path / "w.toml"
    f.write_text(
        'rig = "bench"\n[zenoh]\nlisten = ["tcp/127.0.0.1:7500"]\n'
        '[[arms]]\nname = "left"\ncan = { interface = "virtual", channel = "arm-left" }\n'
        '[[nodes]]\nname = "sys"\nkind = "system"\nrestart = { policy = "never" }\n'
        "options = { interval_s = 0.5 }\n"
    )
    cfg = load_config(f)
    assert cfg.rig == "bench"
    assert cfg.zenoh.listen == ["tcp/127.0.0.1:7500"]
    assert cfg.arms[0].can.interface == "virtual" and cfg.arms[0].can.bitrate == 1_000_000
    assert cfg.nodes[0].restart.policy == "never" and cfg.nodes[0].options == {"interval_s": 0.5}
    assert cfg.runtime.shutdown_timeout_s == Config().runtime.shutdown_timeout_s


def test_type_errors_name_the_field() -> None:
    with pytest.raises(ConfigError) as info:
        parse_config({"arms": [{"name": "left", "can": {"channel": 0}}]}, "x.toml")
    assert info.value.problems == ["$.arms[0].can.channel: expected str, got int"]


def test_semantic_errors_are_all_reported() -> None:
    data = {
        "rig": "lab/one",
        "nodes": [
            {"name": "system", "kind": "system", "options": {"interval_s": "1s"}},
            {"name": "system", "kind": "system"},
            {"name": "cam", "kind": "kinect"},
        ],
    }
    with pytest.raises(ConfigError) as info:
        parse_config(data, "x.toml")
    problems = info.value.problems
    assert any(p.startswith("$.rig: 'lab/one' is not a valid key chunk") for p in problems)
    assert "$.nodes[0].options.interval_s: expected float, got str" in problems
    assert "$.nodes[1].name: duplicate node name 'system'" in problems
    assert any(p.startswith("$.nodes[2].kind: unknown node kind 'kinect'") for p in problems)


def test_node_kind_by_import_path_and_bad_path() -> None:
    ok = parse_config({"nodes": [{"name": "e", "kind": "helpers.nodes:Echo"}]})
    assert ok.nodes[0].kind == "helpers.nodes:Echo"
    with pytest.raises(ConfigError, match=r"\$\.nodes\[0\]\.kind: cannot find node kind 'helpers.nope:Echo'"):
        parse_config({"nodes": [{"name": "e", "kind": "helpers.nope:Echo"}]})
    # A module:Class is found, not imported, by a check; the runtime imports it and checks its class.
    cfg = parse_config({"nodes": [{"name": "e", "kind": "helpers.nodes:Nope"}]})
    (problem,) = semantic_errors(cfg, import_plugins=True)
    assert problem.startswith("$.nodes[0].kind: cannot load node kind 'helpers.nodes:Nope'")


def test_toml_syntax_error_names_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('rig = "a"\n[zenoh\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: invalid TOML: .*line 2"):
        load_config(f)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_config(tmp_path / "nope.toml")


def test_deploy_example_validates() -> None:
    load_config(REPO / "deploy" / "wamrt.toml")


def _wamrt(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wamrt", *args], capture_output=True, text=True, timeout=60)


def test_config_check_cli_prints_every_error_and_exits_nonzero(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text('[[arms]]\nname = "left"\ncan = { channel = 1 }\n[runtime]\nlog_level = "loud"\n')
    r = _wamrt("config", "check", str(f))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert f"{f}: $.arms[0].can.channel: expected str, got int" in lines
    assert (
        f"{f}: $.runtime.log_level: invalid enum value 'loud' (expected one of: 'debug', 'info', "
        "'warning', 'error')" in lines
    )
    assert "Traceback" not in r.stderr


def test_the_daemon_refuses_an_invalid_config_with_exit_2(tmp_path: Path) -> None:
    """`wamrt run` (what systemd starts) exits 2 on an invalid config, listing every problem; `config check`
    reports the same problems with exit 1 (a check that found problems, not a failed command)."""
    f = tmp_path / "bad.toml"
    f.write_text('[[arms]]\nname = "left"\ncan = { channel = 1 }\n[runtime]\nlog_level = "loud"\n')
    run = _wamrt("run", "--config", str(f))
    check = _wamrt("config", "check", str(f))
    assert (run.returncode, check.returncode) == (2, 1)
    assert run.stderr == check.stderr and f"{f}: $.arms[0].can.channel: expected str, got int" in run.stderr
    assert "Traceback" not in run.stderr


def test_config_check_cli_ok(tmp_path: Path) -> None:
    f = tmp_path / "good.toml"
    f.write_text('rig = "ok"\n')
    r = _wamrt("config", "check", str(f))
    assert r.returncode == 0 and r.stdout.strip() == f"{f}: ok"


def test_constraints_name_the_field() -> None:
    data = {"zenoh": {"lease_ms": 5}, "nodes": [{"name": "s", "kind": "system", "stop_timeout_s": 0}]}
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    assert info.value.problems == [
        "$.zenoh.lease_ms: expected int >= 100, got 5",
        "$.nodes[0].stop_timeout_s: expected float > 0.0, got 0",
    ]


@pytest.mark.parametrize(
    ("data", "says"),
    [
        ({"zenoh": {"listen": ["127.0.0.1:7447"]}}, "$.zenoh.listen[0]: '127.0.0.1:7447': not a zenoh endpoint"),
        ({"zenoh": {"connect": ["tcp/127.0.0.1"]}}, "tcp endpoint without a port"),
        ({"zenoh": {"listen": ["tcp/127.0.0.1:70000"]}}, "port 70000 is out of range"),
        ({"zenoh": {"listen": ["tcp/:7447"]}}, "no host before the port"),
        (
            {"zenoh": {"listen": ["tcp/127.0.0.1:7447"], "connect": ["tcp/127.0.0.1:7447"]}},
            "the daemon would connect to itself",
        ),
        ({"zenoh": {"connect": ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7447"]}}, "is listed twice"),
        (
            {
                "arms": [
                    {"name": "left", "can": {"options": {"port": 29536}}},
                    {"name": "right", "can": {"options": {"port": 29536}}},
                ]
            },
            "$.arms[1].can: arm 'right' is on the same bus as arm 'left' (socketcand 127.0.0.1:29536/can0)",
        ),
    ],
)
def test_config_check_cross_checks_the_endpoints(data: dict, says: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert any(says in p for p in err.value.problems), err.value.problems


def test_distinct_endpoints_and_buses_pass() -> None:
    parse_config(
        {
            "zenoh": {
                "listen": ["tcp/127.0.0.1:7447", "unixsock-stream//run/wamrt.sock"],
                "connect": ["tcp/[::1]:7448"],
            },
            "arms": [
                {"name": "left", "can": {"options": {"port": 29536}}},
                {"name": "right", "can": {"options": {"port": 29537}}},
                {"name": "third", "can": {"interface": "socketcan", "channel": "can1"}},
            ],
        }
    )


def test_config_check_notes_the_files_this_machine_lacks(tmp_path: Path) -> None:
    there = tmp_path / "user.oni"
    there.write_bytes(b"")
    cfg = tmp_path / "site.toml"
    cfg.write_text(
        f"""
[[nodes]]
name = "replay"
kind = "skeleton"
backend = "jsonl"
options.source = {{ file = "{tmp_path / "nope.jsonl"}" }}
options.record = "{tmp_path / "no-dir" / "frames.jsonl"}"

[[nodes]]
name = "user"
kind = "skeleton"
backend = "oni"
options.source = {{ file = "{there}" }}
"""
    )
    r = subprocess.run([sys.executable, "-m", "wamrt", "config", "check", str(cfg)], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"{cfg}: ok"  # notes, not errors: a config may be for elsewhere
    notes = r.stderr.strip().splitlines()
    assert notes == [
        f"{cfg}: note: $.nodes[0].options.record: the directory '{tmp_path / 'no-dir'}' does not exist on this machine",
        f"{cfg}: note: $.nodes[0].options.source.file: '{tmp_path / 'nope.jsonl'}' is not a file on this machine",
    ]
