"""The plug-in registry (wamrt.plugins): built-ins, entry points, module:Class, and config checks that import
no node module."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from wamrt import plugins
from wamrt.config import parse_config
from wamrt.errors import ConfigError
from wamrt.node import Node, node_class

ALL_KINDS = """
[[nodes]]
name = "system"
kind = "system"
[[nodes]]
name = "emulator"
kind = "emulator"
[[nodes]]
name = "user"
kind = "skeleton"
options.source = {{ skill = 0.4 }}
[[nodes]]
name = "replay"
kind = "skeleton"
backend = "jsonl"
options.source = {{ file = "x.jsonl", {jsonl_extra} }}
[[nodes]]
name = "camera"
kind = "skeleton"
backend = "oni"
options.source = {{ file = "x.oni" }}
[[nodes]]
name = "rendered"
kind = "skeleton"
backend = "rendered"
[[nodes]]
name = "wam"
kind = "wam"
[[nodes]]
name = "intervention"
kind = "intervention"
[[nodes]]
name = "trajectories"
kind = "trajectories"
[[nodes]]
name = "learner"
kind = "learner"
[[nodes]]
name = "kinematic"
kind = "emulator"
backend = "kinematic"
"""

CHECK_AND_LIST_MODULES = """
import json, sys
from wamrt.cli import main  # `wamrt config check FILE` (entry() ends with os._exit)
code = main(["config", "check", sys.argv[1]])
print(json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""


def _targets() -> set[str]:
    """The modules of every built-in plug-in (the heavy ones: nodes, sources, plants)."""
    groups = (plugins.BUILTIN_NODES, plugins.BUILTIN_SKELETON_SOURCES, plugins.BUILTIN_PLANTS)
    return {b.target.partition(":")[0] for g in groups for b in g.values()}


def test_config_check_imports_no_node_module(tmp_path: Path) -> None:
    f = tmp_path / "all.toml"
    f.write_text(ALL_KINDS.format(jsonl_extra="speed = 2.0"))
    r = subprocess.run(
        [sys.executable, "-c", CHECK_AND_LIST_MODULES, str(f)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["code"] == 0, r.stderr
    loaded = set(out["modules"])
    assert "mujoco" not in loaded
    assert not loaded & _targets(), sorted(loaded & _targets())
    assert not {m for m in loaded if m.startswith("wamrt.") and m.endswith(".node") and m != "wamrt.node"}


def test_a_misspelt_source_option_is_named_with_its_path() -> None:
    data = {
        "nodes": [
            {"name": "system", "kind": "system"},
            {"name": "user", "kind": "skeleton"},
            {"name": "replay", "kind": "skeleton", "backend": "jsonl", "options": {"source": {"file": "x", "sped": 2}}},
        ]
    }
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    assert info.value.problems == ["$.nodes[2].options.source.sped: unknown field (did you mean `speed`?)"]


def test_config_check_cli_reports_a_misspelt_source_option(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(ALL_KINDS.format(jsonl_extra="sped = 2.0"))
    r = subprocess.run(
        [sys.executable, "-m", "wamrt", "config", "check", str(f)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 1
    assert f"{f}: $.nodes[3].options.source.sped: unknown field (did you mean `speed`?)" in r.stderr.splitlines()


def test_unknown_names_list_the_built_ins() -> None:
    data = {
        "nodes": [
            {"name": "cam", "kind": "kinect"},
            {"name": "user", "kind": "skeleton", "backend": "kinect"},
            {"name": "arm", "kind": "emulator", "backend": "bullet"},
            {"name": "user2", "kind": "skeleton", "options": {"source": {"skil": 0.3}}},
        ]
    }
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    problems = info.value.problems
    assert problems[0].startswith("$.nodes[0].kind: unknown node kind 'kinect' (built-in: emulator, intervention,")
    assert problems[1].startswith("$.nodes[1].backend: unknown skeleton source 'kinect' (built-in: jsonl, mcap, oni,")
    assert problems[2].startswith("$.nodes[2].backend: unknown emulator plant 'bullet' (built-in: kinematic, mujoco;")
    assert problems[3] == "$.nodes[3].options.source.skil: unknown field (did you mean `skill`?)"
    assert len(problems) == 4


@pytest.mark.parametrize("group", list(plugins.GROUPS.values()), ids=lambda g: g.group)
def test_every_built_in_loads_and_its_options_are_its_class_options(group: plugins.Group) -> None:
    for name, builtin in group.builtins.items():
        cls = group.load(name, object)
        assert group.options(name) is plugins.import_target(builtin.options) is cls.Options, name


def test_a_kind_from_an_entry_point_and_from_module_class(monkeypatch: pytest.MonkeyPatch) -> None:
    def fake(group: str) -> list[EntryPoint]:
        return [EntryPoint("echo", "helpers.nodes:Echo", group)] if group == "wamrt.nodes" else []

    monkeypatch.setattr(plugins, "entry_points", fake)
    from helpers.nodes import Echo

    assert node_class("echo") is Echo
    assert node_class("helpers.nodes:Echo") is Echo
    parse_config({"nodes": [{"name": "e", "kind": "echo"}]})
    with pytest.raises(plugins.PluginError, match="is not a Node class"):
        plugins.NODES.load("wamrt.messages:Ping", Node)
