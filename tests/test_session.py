"""zenoh configuration: loopback-only defaults, tool sessions, config files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from wamrt.config import ZenohConfig
from wamrt.errors import WamrtError
from wamrt.session import daemon_config, tool_config, tool_endpoints

REPO = Path(__file__).resolve().parents[1]


def _get(cfg, path: str):
    return json.loads(cfg.get_json(path))


def test_default_is_loopback_peer_without_scouting() -> None:
    cfg = daemon_config(ZenohConfig())
    assert _get(cfg, "mode") == "peer"
    assert _get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(cfg, "scouting/multicast/enabled") is False
    assert _get(cfg, "scouting/gossip/enabled") is False


def test_tools_connect_where_the_daemon_listens() -> None:
    zc = ZenohConfig(listen=["tcp/0.0.0.0:7600", "tcp/[::]:7601"])
    assert tool_endpoints(zc) == ["tcp/127.0.0.1:7600", "tcp/127.0.0.1:7601"]
    cfg = tool_config(zc)
    assert _get(cfg, "mode") == "client"
    assert _get(cfg, "listen/endpoints") == []
    assert _get(cfg, "scouting/multicast/enabled") is False


def test_tools_of_a_client_daemon_go_to_its_router() -> None:
    zc = ZenohConfig(mode="client", listen=[], connect=["tcp/127.0.0.1:7700"])
    assert tool_endpoints(zc) == ["tcp/127.0.0.1:7700"]


def test_raw_options_and_bad_values() -> None:
    cfg = daemon_config(ZenohConfig(options={"transport/link/tx/lease": 2000}))
    assert _get(cfg, "transport/link/tx/lease") == 2000
    with pytest.raises(WamrtError, match="cannot set no/such/key"):
        daemon_config(ZenohConfig(options={"no/such/key": 1}))


def test_config_file_is_the_base(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:7801"] },'
        " scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }"
    )
    cfg = daemon_config(ZenohConfig(config_file=str(f), connect=["tcp/127.0.0.1:7802"]))
    assert _get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:7801"]
    assert _get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7802"]
    with pytest.raises(WamrtError, match="zenoh config file"):
        daemon_config(ZenohConfig(config_file=str(tmp_path / "missing.json5")))


@pytest.mark.parametrize("name", ["peer-loopback.json5", "router.json5", "client-tls.json5"])
def test_shipped_zenoh_configs_parse(name: str) -> None:
    daemon_config(ZenohConfig(config_file=str(REPO / "deploy" / "zenoh" / name)))
