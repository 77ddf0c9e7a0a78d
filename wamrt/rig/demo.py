"""``wamrt demo``: the paper's loop on embedded defaults, no hardware and no config file.

Three processes (five with ``--dual``: an emulator and a driver per arm), as a lab would run them:
``wamrt emulate`` (the WAM's pucks and safety module on a socketcand server on 127.0.0.1, a MuJoCo plant
with the bottles), ``wamrt run`` hosting the WAM driver (its 500 Hz loop alone in its process; one per arm
with ``--dual``), and this process hosting the skeleton source (the
synthetic user), the intervention FSM, the trajectory store and the learner. Then: the nominal straight
line (it knocks the bottles), N runs the synthetic user corrects, HGL (or HGAL with ``--hgal``) on the
stored samples, the learned trajectory replayed on the emulated arm(s); a report and a top view of every
tool path. The bottles are stood up again before every run (an emulator-only operator action).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import numpy as np

from wamrt import keys
from wamrt.bus import Bus
from wamrt.config import Config, NodeConfig, RuntimeConfig, ZenohConfig
from wamrt.errors import WamrtError
from wamrt.files import atomic_write_json
from wamrt.messages import (
    ArmCommand,
    ArmState,
    InterventionCommand,
    InterventionState,
    LearnRequest,
    PendantCommand,
    SafetyStatus,
    TrajectoryRecord,
)
from wamrt.runtime import Runtime
from wamrt.session import free_loopback_port, tool_config
from wamrt.task import SINGLE, Task, task
from wamrt.trajectories.store import TrajectoryStore

RIG = "demo"
ARM = "arm1"
RUN_TIMEOUT_S = float(os.environ.get("WAMRT_DEMO_RUN_TIMEOUT", 90.0))


def driver_config(zenoh_port: int, emu_endpoint: str, can_port: int, arm: str = ARM, period_s: float = 0.002) -> str:
    return f'''rig = "{RIG}"
[zenoh]
listen = ["tcp/127.0.0.1:{zenoh_port}"]
connect = ["{emu_endpoint}"]
[runtime]
switch_interval_s = 0.0005
[[nodes]]
name = "wam-{arm}"
kind = "wam"
critical = true
[nodes.options]
arm = "{arm}"
wake_settle_s = 0.3
fifo_priority = 80
period_s = {period_s}
[nodes.options.can]
interface = "socketcand"
channel = "can0"
options = {{ port = {can_port} }}
'''


def skeleton_source(skeleton: str, out_dir: Path, seed: int, task_name: str) -> dict[str, object]:
    source: dict[str, object] = {"skill": "practised", "seed": seed, "watch_first": 1, "task": task_name}
    if skeleton == "oni":
        source["record"] = str(out_dir / "user.oni")
    return source


def skeleton_config(zenoh_port: int, endpoints: list[str], source: dict[str, object], task_name: str) -> str:
    """The daemon of the ``rendered`` skeleton source (``--skeleton oni``): rendering, 16zT coding and hand
    tracking are ~20 ms of CPU a frame, which beside the host's nodes (one GIL) would not reach 30 frames/s."""
    options = "\n".join(f"{k} = {json.dumps(v)}" for k, v in source.items())
    return f'''rig = "{RIG}"
[zenoh]
listen = ["tcp/127.0.0.1:{zenoh_port}"]
connect = {json.dumps(endpoints)}
[[nodes]]
name = "user"
kind = "skeleton"
backend = "rendered"
[nodes.options]
arms_task = "{task_name}"
[nodes.options.source]
{options}
'''


def host_config(endpoints: list[str], state_dir: Path, skeleton: str, out_dir: Path, seed: int,
                task_name: str = "single", listen_port: int | None = None) -> Config:  # fmt: skip
    nodes = [
        NodeConfig(name="system", kind="system"),
        NodeConfig(name="trajectories", kind="trajectories"),
        NodeConfig(name="intervention", kind="intervention",
                   options={"source": "synthetic", "reset_scene": True, "task": task_name}),
        NodeConfig(name="learner", kind="learner"),
    ]  # fmt: skip
    if skeleton != "oni":  # the rendered source runs in a daemon of its own (skeleton_config)
        source = skeleton_source(skeleton, out_dir, seed, task_name)
        nodes.insert(3, NodeConfig(name="user", kind="skeleton", backend="synthetic",
                                   options={"source": source, "arms_task": task_name}))  # fmt: skip
    port = listen_port or free_loopback_port()
    return Config(
        rig=RIG,
        zenoh=ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"], connect=endpoints),
        runtime=RuntimeConfig(state_dir=str(state_dir)),
        nodes=nodes,
    )


@contextlib.contextmanager
def child(
    argv: list[str], log: Path, ready_port: int | None = None, timeout: float = 30.0
) -> Iterator[subprocess.Popen]:  # type: ignore[type-arg]
    """A wamrt child process (stderr to *log*), stopped with SIGTERM on exit; waits for *ready_port* to listen."""
    with log.open("w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "wamrt", *argv], stdout=subprocess.DEVNULL, stderr=err,
                                stdin=subprocess.DEVNULL)  # fmt: skip
    try:
        if ready_port is not None:
            deadline = time.monotonic() + timeout
            while True:
                with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", ready_port), 0.2):
                    break
                if proc.poll() is not None or time.monotonic() > deadline:
                    tail = log.read_text()[-800:]
                    raise WamrtError(f"`wamrt {argv[0]}` did not start (see {log}): {tail.strip()}")
                time.sleep(0.05)
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@contextlib.asynccontextmanager
async def host(cfg: Config) -> AsyncIterator[Bus]:
    rt = Runtime(cfg)
    task = asyncio.create_task(rt.run())
    try:
        await asyncio.wait_for(rt.ready.wait(), 30)
        # Ctrl-C / SIGTERM cancel the demo itself (the runtime's own handlers would stop only the nodes):
        # every context on the way out then stops its part, down to the child processes.
        loop, me = asyncio.get_running_loop(), asyncio.current_task()
        assert me is not None
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, me.cancel)
        async with await Bus.open(tool_config(cfg.zenoh), "the demo's monitor session") as bus:
            yield bus
    finally:
        rt.request_stop("demo finished")
        await task


async def activate(bus: Bus, arm: str, timeout: float = 10.0) -> None:
    """Shift+Activate on *arm*'s emulated pendant, then until its driver reports the arm ACTIVE."""
    sub = bus.subscribe(keys.arm(RIG, arm, "state"), ArmState, maxsize=4)
    try:
        if not await bus.get(keys.arm(RIG, arm, "pendant"), SafetyStatus, payload=PendantCommand(action="activate")):
            raise WamrtError(f"{arm}: the emulated pendant did not answer Shift+Activate")
        async with asyncio.timeout(timeout):
            while (await sub.recv()).msg.safety != "ACTIVE":
                pass
    except TimeoutError:
        raise WamrtError(f"{arm}: not ACTIVE {timeout:.0f} s after Shift+Activate") from None
    finally:
        sub.close()


class ArmFault(WamrtError):
    """An arm faulted during a run (the safety module idled it, or the driver stopped commanding it)."""


async def play(
    bus: Bus, trajectory: str | None, what: str, arms: tuple[str, ...] = (ARM,)
) -> tuple[TrajectoryRecord, float]:
    """One run (approach, play, maybe an intervention): the record the store kept, and its duration."""
    states = bus.subscribe(keys.intervention(RIG), InterventionState, maxsize=64)
    arm_states = [bus.subscribe(keys.arm(RIG, a, "state"), ArmState, maxsize=4) for a in arms]
    t0 = time.monotonic()
    replies = await bus.get(keys.intervention(RIG, "command"), InterventionState, timeout=5,
                            payload=InterventionCommand(action="start", trajectory=trajectory))  # fmt: skip
    if not replies or replies[0].msg is None:
        raise WamrtError(f"{what}: the intervention node did not start the run: {replies}")
    started = replies[0].msg.seq  # states queued before the start (the last run's "done") are not this run's
    s = None
    try:
        async with asyncio.timeout(RUN_TIMEOUT_S):
            while True:
                s = (await states.recv()).msg
                for name, sub in zip(arms, arm_states, strict=True):
                    a = sub.latest()
                    if a is not None and a.msg is not None and (a.msg.fault or a.msg.safety != "ACTIVE"):
                        # faulted in the driver, or idled by the safety module (a heartbeat, velocity or torque
                        # fault): either way the run cannot go on until the operator recovers the arm
                        why = a.msg.fault or f"safety module {a.msg.safety}: {a.msg.message}"
                        raise ArmFault(f"{what}: {name} stopped: {why}")
                if s.sample is not None and s.phase == "done" and s.seq > started:
                    break
    except TimeoutError:
        last = "no state" if s is None else f"{s.phase} at point {s.index}, {s.hold_reason or 'no hold'}"
        raise WamrtError(f"{what}: the run did not finish within {RUN_TIMEOUT_S:.0f} s ({last})") from None
    finally:
        states.close()
        for sub in arm_states:
            sub.close()
    return await _record(bus, s.sample), time.monotonic() - t0


async def _record(bus: Bus, rid: str) -> TrajectoryRecord:
    replies = await bus.get(keys.trajectories(RIG, f"get/{rid}"), TrajectoryRecord, timeout=5)
    if not replies or replies[0].msg is None:
        raise WamrtError(f"the store did not return {rid}: {replies}")
    return replies[0].msg


def describe(rec: TrajectoryRecord) -> str:
    knocked = "?" if rec.knocked is None else (", ".join(rec.knocked) or "none")
    b = "?" if rec.knocked is None else len(rec.knocked)
    reward = rec.reward if rec.reward is not None else float("nan")
    return f"B = {b} ({knocked}), path {rec.path_length or 0:.3f} m, reward R = {reward:.3f}"


def top_view(runs: list[tuple[str, TrajectoryRecord]], learned: TrajectoryRecord, path: Path, t: Task = SINGLE) -> Path:
    """One panel per arm, in its robot frame: the nominal line, every measured tool path, the learned one."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wamrt.files import atomic_write_bytes

    fig, axes = plt.subplots(1, len(t.arms), figsize=(6 * len(t.arms), 4.5), squeeze=False)
    for a, ax in zip(t.arms, axes[0], strict=True):
        line = a.line()
        ax.plot(line[:, 1], line[:, 0], "k:", label="nominal (commanded)")
        for label, rec in runs:
            p = np.asarray(rec.arms[a.arm].points)
            style = {"color": "0.65", "lw": 0.9} if label.startswith("correction") else {"lw": 2}
            if label.startswith("correction"):
                label = "user corrections" if label == "correction 1" else "_nolegend_"
            ax.plot(p[:, 1], p[:, 0], label=label, **style)
        lp = np.asarray(learned.arms[a.arm].points)
        ax.plot(lp[:, 1], lp[:, 0], "--", lw=1.5, label=f"learned ({learned.method}, commanded)")
        for name, (bx, by) in a.bottles.items():
            ax.add_patch(plt.Circle((by, bx), t.bottle_radius, color="tab:green", alpha=0.6))
            ax.add_patch(plt.Circle((by, bx), t.clearance, fill=False, ls="--", color="tab:green"))
            ax.annotate(name, (by, bx), ha="center", va="center", fontsize=7)
        ax.set_xlabel(f"y [m] ({a.arm}'s robot frame)")
        ax.set_ylabel("x [m]")
        ax.set_aspect("equal")
        ax.invert_xaxis()
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=3)
        ax.set_title(f"wamrt demo: {a.arm}'s tool paths measured on the emulated arm", fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


# The dual-arm demo's control period. 500 Hz fits on 2 cores with one emulator process per arm (with both
# arms in one emulator process it did not, even at 250 Hz); a slower host can use the driver's period_s.
DUAL_PERIOD_S = 0.002


@contextlib.asynccontextmanager
async def demo_rig(out: Path, skeleton: str = "synthetic", seed: int = 3,
                   task_name: str = "single") -> AsyncIterator[tuple[Bus, dict[str, int]]]:  # fmt: skip
    """The demo's processes started, the drivers up and the arms activated: (the monitor bus, pids).

    Single arm: ``wamrt emulate``, ``wamrt run`` (the driver), this process. Dual arm: per arm an emulator
    process (its part of the dual scene) and a driver daemon, so that neither arm's real-time
    work shares a process (or a GIL) with the other's.
    """
    arms = [a.arm for a in task(task_name).arms]
    period = 0.002 if len(arms) == 1 else DUAL_PERIOD_S
    with tempfile.TemporaryDirectory(prefix="wamrt-demo-") as tmp, contextlib.ExitStack() as stack:
        tmpdir = Path(tmp)
        (tmpdir / "emulator.toml").write_text(f'rig = "{RIG}"\n')
        endpoints, pids = [], {}
        for i, arm in enumerate(arms):
            can_port, emu_port, drv_port = free_loopback_port(), free_loopback_port(), free_loopback_port()
            emu_ep, drv_ep = f"tcp/127.0.0.1:{emu_port}", f"tcp/127.0.0.1:{drv_port}"
            (tmpdir / f"driver-{arm}.toml").write_text(driver_config(drv_port, emu_ep, can_port, arm, period))
            emulate = ["emulate", "--config", str(tmpdir / "emulator.toml"), "--arm", arm, "--port", str(can_port),
                       "--listen", emu_ep, "--fifo", "70"]  # fmt: skip
            if len(arms) > 1:
                emulate += ["--scene-arm", str(i + 1)]
            suffix = "" if len(arms) == 1 else f"-{arm}"
            emu = stack.enter_context(child(emulate, out / f"emulator{suffix}.log", can_port))
            drv = stack.enter_context(child(["run", "--config", str(tmpdir / f"driver-{arm}.toml")],
                                            out / f"driver{suffix}.log", drv_port))  # fmt: skip
            endpoints += [emu_ep, drv_ep]
            pids |= {f"emulator{suffix}": emu.pid, f"driver{suffix}": drv.pid}
        host_port = free_loopback_port()
        if skeleton == "oni":
            skel_port = free_loopback_port()
            (tmpdir / "skeleton.toml").write_text(skeleton_config(
                skel_port, [*endpoints, f"tcp/127.0.0.1:{host_port}"],
                skeleton_source(skeleton, out, seed, task_name), task_name))  # fmt: skip
            skel = stack.enter_context(child(["run", "--config", str(tmpdir / "skeleton.toml")], out / "skeleton.log",
                                             skel_port))  # fmt: skip
            endpoints.append(f"tcp/127.0.0.1:{skel_port}")
            pids["skeleton"] = skel.pid
        cfg = host_config(endpoints, out / "state", skeleton, out, seed, task_name, listen_port=host_port)
        async with host(cfg) as bus:
            for arm in arms:
                sub = bus.subscribe(keys.arm(RIG, arm, "state"), ArmState, maxsize=4)
                try:
                    async with asyncio.timeout(30):
                        while (await sub.recv()).msg.phase != "waiting":  # the driver's start-up completed
                            pass
                except TimeoutError:
                    raise WamrtError(f"{arm}: the driver's start-up did not complete within 30 s") from None
                finally:
                    sub.close()
                await activate(bus, arm)
            yield bus, pids | {"demo": os.getpid()}


async def recover(bus: Bus, arms: tuple[str, ...] = (ARM,)) -> None:
    """The operator after a fault: abort the run; per arm Shift-idle, the driver's start-up again
    (``recover``), Shift-activate."""
    await bus.get(keys.intervention(RIG, "command"), InterventionState, payload=InterventionCommand(action="abort"))
    for arm in arms:
        await bus.get(keys.arm(RIG, arm, "pendant"), SafetyStatus, payload=PendantCommand(action="idle"))
        await bus.get(keys.arm(RIG, arm, "command"), ArmState, payload=ArmCommand(action="recover"), timeout=60)
        await activate(bus, arm)


async def play_recovering(
    bus: Bus, trajectory: str | None, what: str, arms: tuple[str, ...], faults: list[str]
) -> tuple[TrajectoryRecord, float]:
    """:func:`play`; if an arm faults, the fault is recorded in *faults*, the arms are recovered and the
    run is played once more (a second fault ends the demo)."""
    try:
        return await play(bus, trajectory, what, arms)
    except ArmFault as err:
        faults.append(str(err))
        print(f"  {err}: recovering the arms (Shift-idle, recover, Shift-activate) and playing it again")
        await recover(bus, arms)
        return await play(bus, trajectory, f"{what} (again)", arms)


async def learn(bus: Bus, method: str, sample_ids: list[str], task_name: str = "single") -> TrajectoryRecord:
    request = LearnRequest(method=method, samples=sample_ids, task=task_name)  # type: ignore[arg-type]
    replies = await bus.get(keys.learner(RIG, "learn"), TrajectoryRecord, timeout=120, target="best", payload=request)
    if not replies or replies[0].msg is None:
        raise WamrtError(f"learning failed: {replies[0].error if replies else 'no learner answered'}")
    return replies[0].msg


async def run_demo(trials: int = 5, hgal: bool = False, skeleton: str = "synthetic", out_dir: str = "wamrt-demo",
                   seed: int = 3, dual: bool = False) -> int:  # fmt: skip
    t_ = task("dual" if dual else "single")
    arms = tuple(a.arm for a in t_.arms)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    timings: dict[str, float] = {}
    state = out / "state"
    async with demo_rig(out, skeleton, seed, t_.name) as (bus, procs):
        timings[f"start-up ({len(procs)} processes, driver start-up, Shift+Activate)"] = time.monotonic() - t_start
        what = "two emulated WAMs (MuJoCo, one process each) + two WAM drivers" if dual else (
            "emulated WAM (MuJoCo) + WAM driver")  # fmt: skip
        print(f"wamrt demo ({t_.name}-arm task): {what} + synthetic user + FSM + store + learner")
        faults: list[str] = []
        nominal, dt = await play_recovering(bus, None, "the nominal run", arms, faults)
        timings["nominal run"] = dt
        print(f"  nominal straight line:   {describe(nominal)}")
        runs = [("nominal", nominal)]
        t0 = time.monotonic()
        samples = []
        for k in range(trials):
            rec, dt = await play_recovering(bus, None, f"correction {k + 1}", arms, faults)
            samples.append(rec)
            runs.append((f"correction {k + 1}", rec))
            a = rec.arms[arms[0]]
            print(f"  correction {k + 1} ({dt:4.1f} s): {describe(rec)}, I_cut {a.cut}, I_con {a.connect}")
        timings[f"{trials} corrected runs"] = time.monotonic() - t0
        method = "HGAL" if hgal else "HGL"
        t0 = time.monotonic()
        learned = await learn(bus, method, [s.id for s in samples], t_.name)
        timings[f"learning ({method})"] = time.monotonic() - t0
        print(f"  learned with {method} from {len(samples)} samples: {learned.note}")
        replay, dt = await play_recovering(bus, learned.id, "the replay", arms, faults)
        timings["replay of the learned trajectory"] = dt
        runs.append(("learned, replayed", replay))
        print(f"  learned, replayed:       {describe(replay)}")
    plot = top_view(runs, learned, out / "demo.png", t_)
    timings["total"] = time.monotonic() - t_start
    print("  timings: " + "; ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    sample_rows = [
        {"id": s.id, "knocked": s.knocked, "reward": s.reward, "cut": s.arms[arms[0]].cut,
         "connect": s.arms[arms[0]].connect}
        for s in samples
    ]  # fmt: skip
    report = {
        "task": t_.name,
        "control_period_s": DUAL_PERIOD_S if dual else 0.002,
        "nominal": {"knocked": nominal.knocked, "reward": nominal.reward, "path_length": nominal.path_length},
        "samples": sample_rows,
        "learned": {"id": learned.id, "method": learned.method, "note": learned.note},
        "replay": {"knocked": replay.knocked, "reward": replay.reward, "path_length": replay.path_length},
        "timings_s": timings,
        "faults": faults,
        "store": str(TrajectoryStore(state).dir),
    }
    atomic_write_json(out / "report.json", report)
    print(f"  bottles knocked: {len(nominal.knocked or [])} before, {len(replay.knocked or [])} after learning")
    if faults:
        print(f"  arm faults (each run played again after the recovery): {'; '.join(faults)}")
    print(f"  wrote {plot}, {out / 'report.json'}; samples in {TrajectoryStore(state).dir}")
    return 0 if replay.knocked == [] else 1
