"""The operator's whole loop from a terminal, against the emulator: only `wamrt` commands after start-up.

Three daemons as on a rig: the emulated arm (`wamrt emulate`), the WAM driver (`wamrt run`), and the host
(store, intervention FSM, synthetic user, learner: `wamrt run`). Then, each as its own process: wait for
the driver, Shift+Activate on the (emulated) pendant, wait until ACTIVE, a corrected run (the user corrects the first),
learn with HGL, replay the learned trajectory; and the refusals an operator meets.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from conftest import EMULATE_RT, driver_nodes, env_for_child, free_port

from wamrt.rig import demo
from wamrt.rig.configs import to_toml

RIG = demo.RIG


def wamrt(*argv: str, timeout: float = 150.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "wamrt", *argv], capture_output=True, text=True, timeout=timeout, env=env_for_child()
    )


def ok(*argv: str) -> str:
    r = wamrt(*argv)
    assert r.returncode == 0, (argv, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    return r.stdout.strip()


def test_correction_learn_replay_with_cli_commands_only(start_daemon, tmp_path: Path) -> None:
    can_port = free_port()
    emu = start_daemon(command=("emulate", "--port", str(can_port), *EMULATE_RT), rig=RIG)
    drv = start_daemon(nodes=driver_nodes({"arm1": can_port}), rig=RIG, connect=(emu.endpoint,))
    host_cfg = demo.host_config([emu.endpoint, drv.endpoint], tmp_path / "state", "synthetic", tmp_path, seed=3)
    for node in host_cfg.nodes:  # the user corrects the first run (the demo's user watches one first: the
        if node.kind == "skeleton":  # nominal run's B = 2 is checked end to end by tests/rig/test_demo.py)
            node.options["source"]["watch_first"] = 0
    text = to_toml(host_cfg)
    host = start_daemon(
        nodes=text[text.index("[[nodes]]") :],
        rig=RIG,
        connect=(emu.endpoint, drv.endpoint),
        extra=f'[runtime]\nstate_dir = "{tmp_path / "state"}"',
    )
    c = ("--config", str(host.config))  # the tools find all three daemons through the host's config

    assert "arm1: waiting" in ok("arm", "arm1", "wait", *c)  # the driver's start-up completed
    assert "ACTIVE" in ok("pendant", "activate", *c)
    state = json.loads(ok("arm", "arm1", "wait", "--until", "active", "--json", *c))
    assert state["safety"] == "ACTIVE" and state["fault"] is None

    corrected = ok("trial", "start", "--wait", "--json", *c)
    sample = json.loads(corrected)
    assert sample["kind"] == "sample" and sample["knocked"] == [], sample

    learned = ok("learn", "hgl", "--samples", sample["id"], *c)
    m = re.match(r"learned (\S+) with HGL from 1 samples: ", learned)
    assert m, learned

    replay = ok("replay", m.group(1), *c)
    assert re.search(r"stored \S+ \(run\), B = 0 \(none\)", replay), replay


def test_operator_mistakes_get_one_line_errors(start_daemon, tmp_path: Path) -> None:
    """No daemon answers, a refused command, a malformed pose: exit 2, `wamrt: error: ...`, no traceback."""
    host = start_daemon(rig=RIG)  # a daemon without a driver, an FSM or a learner
    c = ("--config", str(host.config))
    for argv, says in [
        (("arm", "arm1", "hold", "--timeout", "1", *c), "arm1 hold: no WAM driver answered"),
        (("arm", "arm1", "state", "--timeout", "0.5", *c), "arm1: no state from its driver within 0.5 s"),
        (("arm", "arm1", "move", *c), "arm move: give the joint pose"),
        (("arm", "arm1", "home", "0.1", *c), "arm home: takes no joint pose"),
        (("trial", "abort", "--timeout", "1", *c), "run abort: no intervention node answered"),
        (("trial", "pause", "--trajectory", "x", *c), "trial pause: --trajectory goes with start"),
    ]:
        r = wamrt(*argv, timeout=60)
        assert r.returncode == 2, (argv, r.stdout, r.stderr)
        assert r.stderr.strip() == f"wamrt: error: {says}" or r.stderr.startswith(f"wamrt: error: {says}"), r.stderr
        assert "Traceback" not in r.stderr
    r = wamrt("arm", "arm1", "state", "--timeout", "-1", *c, timeout=60)
    assert r.returncode == 2 and "--timeout" in r.stderr and "-1" in r.stderr, r.stderr
