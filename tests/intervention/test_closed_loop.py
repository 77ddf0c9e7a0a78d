"""The loop of the paper in real time: ``wamrt emulate`` (MuJoCo, bottles) in its own process; in this
process the daemon's nodes: the WAM driver, the synthetic user as the skeleton source, the intervention FSM
and the trajectory store. The emulator's bottles say what the runs knocked over. (The nominal run without a user,
B = 2 as MuJoCo's bottles fall, is checked end to end by tests/rig/test_demo.py.)"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
from conftest import EMULATE_RT, driver_nodes, free_port

from wamrt import keys
from wamrt.bus import Bus
from wamrt.config import Config, NodeConfig, RuntimeConfig, ZenohConfig
from wamrt.messages import ArmState, InterventionCommand, InterventionState, PendantCommand, SafetyStatus
from wamrt.rig import launch
from wamrt.task import SINGLE
from wamrt.trajectories.store import TrajectoryStore, sample_of

RIG = "loop"


def daemon_config(endpoints: list[str], state_dir: Path, user: bool, task: str = "single") -> Config:
    nodes = [
        NodeConfig(name="trajectories", kind="trajectories"),
        NodeConfig(
            name="intervention",
            kind="intervention",
            options={"autostart": True, "source": "synthetic" if user else "user", "task": task},
        ),
    ]
    if user:
        nodes.append(
            NodeConfig(
                name="user",
                kind="skeleton",
                backend="synthetic",
                options={"source": {"skill": "practised", "seed": 3, "task": task}, "arms_task": task},
            )
        )
    return Config(
        rig=RIG,
        zenoh=ZenohConfig(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=endpoints),
        runtime=RuntimeConfig(state_dir=str(state_dir)),
        nodes=nodes,
    )


@contextlib.asynccontextmanager
async def daemon(cfg: Config) -> AsyncIterator[Bus]:
    async with launch.hosted(cfg, ready_timeout=20) as host:
        yield host.bus


async def one_run(start_daemon, tmp_path: Path, user: bool, task: str = "single", plant: str = "mujoco"):  # type: ignore[no-untyped-def]
    can_port = free_port()
    arms = ["arm1"] if task == "single" else ["arm1", "arm2"]
    extra = ["--plant", plant] + ([] if task == "single" else ["--arm", "arm1", "--arm", "arm2"])
    emu = start_daemon(command=("emulate", "--port", str(can_port), *EMULATE_RT, *extra), rig=RIG)
    # one daemon per driver: two 500 Hz loops in one process share one GIL
    drivers = [
        start_daemon(nodes=driver_nodes({a: can_port + i}), rig=RIG, connect=(emu.endpoint,))
        for i, a in enumerate(arms)
    ]
    drv = drivers[0]
    try:
        return await _one_run([emu.endpoint, *(d.endpoint for d in drivers)], tmp_path, user, arms, task)
    except AssertionError as err:
        emu.proc.send_signal(signal.SIGTERM)
        drv.proc.send_signal(signal.SIGTERM)
        lines = [x for x in emu.stderr().splitlines() if "wamrt.emulator" in x or "ERROR" in x]
        stalls = [x[:400] for x in drv.stderr().splitlines() if "stalled" in x or "ERROR" in x]
        raise AssertionError(
            f"{err}\nemulator log:\n" + "\n".join(lines[-10:]) + "\ndriver:\n" + "\n".join(stalls[-5:])
        ) from None


async def _one_run(endpoints: list[str], tmp_path: Path, user: bool, arms: list[str], task: str):  # type: ignore[no-untyped-def]
    async with daemon(daemon_config(endpoints, tmp_path, user, task)) as bus:
        for arm in reversed(arms):
            states = bus.subscribe(keys.arm(RIG, arm, "state"), ArmState, maxsize=4)
            async with asyncio.timeout(30):
                while (await states.recv()).msg.phase != "waiting":
                    pass
            pendant = PendantCommand(action="activate")
            assert await bus.get(keys.arm(RIG, arm, "pendant"), SafetyStatus, payload=pendant)
        fsm = bus.subscribe(keys.intervention(RIG), InterventionState, maxsize=16)
        phases: list[str] = []
        last: list[InterventionState] = []
        recoveries: list[str] = []
        try:
            await asyncio.wait_for(watch(bus, fsm, states, phases, last, recoveries), 120)  # approach, 10 s, ...
        except TimeoutError:
            raise AssertionError(
                f"the run did not finish: phases {phases}, recoveries {recoveries}, last state {last[-1:]}"
            ) from None
        return last[-1], phases


async def watch(bus, fsm, states, phases: list[str], last: list[InterventionState], recoveries: list[str]) -> None:  # type: ignore[no-untyped-def]
    """Follow the run to its stored record. An arm that drops out mid-run interrupts it (the run waits for the
    operator); on a loaded host the driver may refuse a timing window and idle the arm. The test then does
    what the operator does, at most 3 times: Shift+Activate again if the arm was idled, and `resume`."""
    while True:
        s = (await fsm.recv()).msg
        last.append(s)
        if not phases or phases[-1] != s.phase:
            phases.append(s.phase)
        arm = states.latest()
        assert arm is None or arm.msg.fault is None, arm.msg.fault
        if s.sample is not None:
            return
        if s.hold_reason.startswith("an arm stopped running") and arm is not None and len(recoveries) < 3:
            a = arm.msg
            if a.phase == "waiting" and a.safety == "IDLE":
                await bus.get(keys.arm(RIG, a.arm, "pendant"), SafetyStatus, payload=PendantCommand(action="activate"))
            elif a.phase == "running":
                recoveries.append(f"resumed in {s.phase} at point {s.index}")
                await bus.get(
                    keys.intervention(RIG, "command"), InterventionState, payload=InterventionCommand(action="resume")
                )


async def test_a_synthetic_user_corrects_the_run_and_no_bottle_falls(start_daemon, tmp_path: Path) -> None:
    s, phases = await one_run(start_daemon, tmp_path, user=True)
    assert [p for p in phases if p != "approach"][-6:] == ["execute", "posture", "follow", "connect", "execute", "done"]
    rec = TrajectoryStore(tmp_path).load(s.sample)
    assert rec.kind == "sample" and rec.source == "synthetic"
    assert rec.knocked == [], rec.knocked  # B = 0 for a good correction
    sample = sample_of(rec)
    assert 0 < sample.cut < sample.connect < 100 and s.cut == sample.cut and s.connect == sample.connect
    original = np.column_stack([SINGLE.arm("arm1").line(), np.full(100, 0.15)])
    np.testing.assert_allclose(sample.original, original, atol=1e-6)
    np.testing.assert_allclose(sample.points[: sample.cut], original[: sample.cut], atol=1e-6)
    np.testing.assert_allclose(sample.points[-(100 - sample.connect) :], original[sample.connect :], atol=1e-6)
    guided = sample.guided
    assert np.abs(guided[:, 0] - 0.5).max() > SINGLE.clearance  # the detour went around the bottles
