"""The ``wam`` node's options: an unsafe configuration never passes ``wamrt config check`` (issue 16).

The safety module's limits come from the configuration (VL2/TL2, written to the module at start-up) and
so does the stale-target hold: each is bounded by what the arm really is (the module's factory limits,
docs/puck-protocol.md §9.2) and by the driver's own motion (its Cartesian cap).
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.wam_options import wam_option_problems

from wamrt.drivers.wam.options import WamOptions
from wamrt.errors import ConfigError

problems = wam_option_problems


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("target_timeout_s", math.inf, "target_timeout_s"),  # the stale hold disabled
        ("target_timeout_s", math.nan, "target_timeout_s"),
        ("target_timeout_s", 60.0, "target_timeout_s"),
        ("target_timeout_s", 0.0, "target_timeout_s"),
        ("velocity_fault_mps", 100.0, "velocity_fault_mps = 100: the safety module's VL2 must lie in (0.25, 1]"),
        ("velocity_fault_mps", math.inf, "velocity_fault_mps = inf"),
        ("velocity_fault_mps", math.nan, "velocity_fault_mps"),
        ("velocity_fault_mps", 1.0001, "velocity_fault_mps = 1.0001"),
        ("velocity_fault_mps", 0.2, "velocity_fault_mps = 0.2"),  # below the driver's own 0.25 m/s
        ("torque_fault_nm", 1000.0, "torque_fault_nm = 1000: the safety module's TL2 must lie in (0, 1.927]"),
        ("torque_fault_nm", 30.0, "torque_fault_nm = 30"),
        ("torque_fault_nm", 2.0, "torque_fault_nm = 2"),
        ("torque_fault_nm", math.inf, "torque_fault_nm = inf"),
        ("torque_fault_nm", -1.0, "torque_fault_nm"),
        ("safety_timeout_s", math.inf, "safety_timeout_s"),
        ("safety_timeout_s", 0.01, "safety_timeout_s"),
        ("max_bad_cycles", 10**6, "max_bad_cycles"),
    ],
)
def test_unsafe_values_are_refused_with_the_field_named(field: str, value: float, says: str) -> None:
    found = problems(**{field: value})
    assert found and all("$.nodes[0].options" in p for p in found), found
    assert any(says in p for p in found), found


def test_the_arm_s_real_limits_pass() -> None:
    assert problems(velocity_fault_mps=1.0, torque_fault_nm=5204 / 2700, target_timeout_s=5.0) == []
    assert problems(velocity_fault_mps=0.5, torque_fault_nm=1.5, target_timeout_s=0.2, safety_timeout_s=0.3) == []
    assert WamOptions().lock_memory and WamOptions().safety_timeout_s == 0.5  # the new keys' defaults


def test_the_review_s_configuration_fails_config_check(tmp_path: Path) -> None:
    f = tmp_path / "unsafe.toml"
    f.write_text(
        'rig = "lab"\n[[nodes]]\nname = "wam-arm1"\nkind = "wam"\n[nodes.options]\n'
        "target_timeout_s = inf\nvelocity_fault_mps = 100.0\ntorque_fault_nm = 1000.0\n"
    )
    r = subprocess.run(
        [sys.executable, "-m", "wamrt", "config", "check", str(f)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert f"{f}: $.nodes[0].options" in r.stderr and "Traceback" not in r.stderr
    for field in ("target_timeout_s", "velocity_fault_mps", "torque_fault_nm"):  # one at a time, each refused
        g = tmp_path / f"{field}.toml"
        value = {"target_timeout_s": "inf", "velocity_fault_mps": "100.0", "torque_fault_nm": "1000.0"}[field]
        g.write_text(f'rig = "lab"\n[[nodes]]\nname = "wam-arm1"\nkind = "wam"\n[nodes.options]\n{field} = {value}\n')
        r = subprocess.run(
            [sys.executable, "-m", "wamrt", "config", "check", str(g)], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 1 and field in r.stderr, (field, r.stderr)


def test_a_wam_node_must_name_one_of_the_rigs_arms_or_bring_its_own_bus(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The deploy example once defined [[arms]] "left" beside a wam node for "arm1": the driver then opened a
    default bus (127.0.0.1:29536) without a word. `config check` names the mismatch."""
    from wamrt.config import load_config

    def check(options: str) -> list[str]:
        f = tmp_path / "c.toml"
        f.write_text(f'[[arms]]\nname = "left"\n[[nodes]]\nname = "w"\nkind = "wam"\n[nodes.options]\n{options}\n')
        try:
            load_config(f)
        except ConfigError as err:
            return err.problems
        return []

    (problem,) = check('arm = "arm1"')
    assert problem.startswith("$.nodes[0].options.arm: 'arm1' is not an [[arms]] entry (defined: left)"), problem
    assert check('arm = "left"') == []
    assert check('arm = "arm1"\ncan = { interface = "socketcand", channel = "can0", options = { port = 29600 } }') == []


def test_the_deploy_examples_commented_wam_node_validates(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from pathlib import Path

    from wamrt.config import load_config

    text = (Path(__file__).parents[3] / "deploy" / "wamrt.toml").read_text()
    start = text.index('# [[nodes]]\n# name = "wam-')
    block = text[start : text.index("#\n", start)]
    f = tmp_path / "wamrt.toml"
    f.write_text(text + "\n" + "\n".join(line.removeprefix("# ") for line in block.splitlines()) + "\n")
    cfg = load_config(f)
    assert cfg.nodes[-1].kind == "wam" and cfg.nodes[-1].options["arm"] == cfg.arms[0].name
