"""``wamrt demo``: the paper's loop on embedded defaults, no hardware and no config file.

Three processes (five with ``--dual``: an emulator and a driver per arm), as a lab would run them:
``wamrt emulate`` (the WAM's pucks and safety module on a socketcand server on 127.0.0.1, a MuJoCo plant
with the bottles), ``wamrt run`` hosting the WAM driver (its 500 Hz loop alone in its process; one per arm
with ``--dual``), and this process hosting the skeleton source (the synthetic user), the intervention FSM,
the trajectory store and the learner. Then: the nominal straight line (it knocks the bottles), N runs the
synthetic user corrects, HGL (or HGAL with ``--hgal``) on the stored samples, the learned trajectory
replayed on the emulated arm(s); a report and a top view of every tool path. The bottles are stood up
again before every run (an emulator-only operator action).

The parts: :mod:`wamrt.rig.launch` starts the processes (each up once it sent READY=1),
:mod:`wamrt.rig.configs` builds their configurations, :mod:`wamrt.rig.client` is the operator,
:mod:`wamrt.rig.plots` draws the top view.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import AsyncIterator
from pathlib import Path

from wamrt.config import Config, NodeConfig, RuntimeConfig
from wamrt.files import atomic_write_json
from wamrt.messages import LearnMethod
from wamrt.progress import Progress
from wamrt.session import free_loopback_port
from wamrt.task import TaskName, task
from wamrt.trajectories.store import TrajectoryStore

from . import launch
from .client import Operator, describe
from .configs import driver_config, endpoint, loopback_zenoh, write_toml
from .plots import top_view

RIG = "demo"
ARM = "arm1"
RUN_TIMEOUT_S = float(os.environ.get("WAMRT_DEMO_RUN_TIMEOUT", 90.0))

# The demo's control period, one arm or two. 500 Hz fits on 2 cores with one emulator process per arm (with
# both arms in one emulator process it did not, even at 250 Hz); a slower host can use the driver's period_s.
PERIOD_S = 0.002


def skeleton_source(skeleton: str, out_dir: Path, seed: int, task_name: TaskName) -> dict[str, object]:
    """The synthetic user's options (a practised user; ``--skeleton oni``: its depth frames recorded)."""
    source: dict[str, object] = {"skill": "practised", "seed": seed, "watch_first": 1, "task": task_name}
    if skeleton == "oni":
        source["record"] = str(out_dir / "user.oni")
    return source


def skeleton_config(listen_port: int, connect: list[str], source: dict[str, object], task_name: TaskName) -> Config:
    """The daemon of the ``rendered`` skeleton source (``--skeleton oni``): rendering, 16zT coding and hand
    tracking are ~20 ms of CPU a frame, which beside the host's nodes (one GIL) would not reach 30 frames/s."""
    node = NodeConfig(
        name="user", kind="skeleton", backend="rendered", options={"arms_task": task_name, "source": source}
    )
    return Config(rig=RIG, zenoh=loopback_zenoh(listen_port, connect), nodes=[node])


def host_config(
    endpoints: list[str],
    state_dir: Path,
    skeleton: str,
    out_dir: Path,
    seed: int,
    task_name: TaskName = "single",
    listen_port: int | None = None,
) -> Config:
    """This process's nodes: system, store, intervention FSM, the synthetic user (unless it runs in a
    daemon of its own), the learner."""
    nodes = [
        NodeConfig(name="system", kind="system"),
        NodeConfig(name="trajectories", kind="trajectories"),
        NodeConfig(
            name="intervention",
            kind="intervention",
            options={"source": "synthetic", "reset_scene": True, "task": task_name},
        ),
        NodeConfig(name="learner", kind="learner"),
    ]
    if skeleton != "oni":  # the rendered source runs in a daemon of its own (skeleton_config)
        source = skeleton_source(skeleton, out_dir, seed, task_name)
        nodes.insert(
            3,
            NodeConfig(
                name="user", kind="skeleton", backend="synthetic", options={"source": source, "arms_task": task_name}
            ),
        )
    runtime = RuntimeConfig(state_dir=str(state_dir))
    return Config(rig=RIG, zenoh=loopback_zenoh(listen_port, endpoints), runtime=runtime, nodes=nodes)


@contextlib.asynccontextmanager
async def demo_rig(
    out: Path, skeleton: str = "synthetic", seed: int = 3, task_name: TaskName = "single"
) -> AsyncIterator[tuple[Operator, dict[str, int]]]:
    """The demo's processes started, the drivers up and the arms activated: (the operator, pids).

    Single arm: ``wamrt emulate``, ``wamrt run`` (the driver), this process. Dual arm: per arm an emulator
    process (its part of the dual scene) and a driver daemon, so that neither arm's real-time work shares a
    process (or a GIL) with the other's.
    """
    arms = [a.arm for a in task(task_name).arms]
    with tempfile.TemporaryDirectory(prefix="wamrt-demo-") as tmp, contextlib.ExitStack() as stack:
        tmpdir = Path(tmp)
        (tmpdir / "emulator.toml").write_text(f'rig = "{RIG}"\n')
        notify = stack.enter_context(launch.NotifyListener())  # one socket: the children start one by one
        endpoints: list[str] = []
        pids: dict[str, int] = {}
        steps = 2 * len(arms) + (skeleton == "oni") + 1 + 2 * len(arms)  # processes, the host, start-up, activation
        bar = Progress(steps, "demo start-up", every_s=0.0)
        for i, arm in enumerate(arms):
            suffix = "" if len(arms) == 1 else f"-{arm}"
            emu_ep, can_port = f"tcp/127.0.0.1:{free_loopback_port()}", free_loopback_port()
            emulate = [
                "emulate",
                "--config",
                str(tmpdir / "emulator.toml"),
                "--arm",
                arm,
                "--port",
                str(can_port),
                "--listen",
                emu_ep,
                "--fifo",
                "70",
            ]
            if len(arms) > 1:
                emulate += ["--scene-arm", str(i + 1)]
            emu = stack.enter_context(
                launch.spawn(emulate, name=f"wamrt emulate ({arm})", notify=notify, log=out / f"emulator{suffix}.log")
            )
            bar.step(note=f"emulated {arm} ready")
            drv_cfg = driver_config(RIG, {arm: can_port}, connect=[emu_ep], period_s=PERIOD_S)
            drv_file = write_toml(drv_cfg, tmpdir / f"driver-{arm}.toml")
            drv = stack.enter_context(
                launch.spawn(
                    ["run", "--config", str(drv_file)],
                    name=f"wamrt run ({arm})",
                    notify=notify,
                    log=out / f"driver{suffix}.log",
                )
            )
            bar.step(note=f"driver of {arm} ready")
            endpoints += [emu_ep, endpoint(drv_cfg)]
            pids |= {f"emulator{suffix}": emu.pid, f"driver{suffix}": drv.pid}
        host_port = free_loopback_port()
        if skeleton == "oni":
            skel_cfg = skeleton_config(
                free_loopback_port(),
                [*endpoints, f"tcp/127.0.0.1:{host_port}"],
                skeleton_source(skeleton, out, seed, task_name),
                task_name,
            )
            skel_file = write_toml(skel_cfg, tmpdir / "skeleton.toml")
            skel = stack.enter_context(
                launch.spawn(
                    ["run", "--config", str(skel_file)],
                    name="wamrt run (skeleton)",
                    notify=notify,
                    log=out / "skeleton.log",
                )
            )
            endpoints.append(endpoint(skel_cfg))
            pids["skeleton"] = skel.pid
            bar.step(note="skeleton daemon ready")
        cfg = host_config(endpoints, out / "state", skeleton, out, seed, task_name, listen_port=host_port)
        # Ctrl-C / SIGTERM cancel the demo itself: every context on the way out stops its part, down to the
        # child processes.
        async with launch.hosted(cfg, session="the demo's monitor session", cancel_on_signals=True) as host:
            operator = Operator(host.bus, RIG, arms, run_timeout_s=RUN_TIMEOUT_S)
            bar.step(note="host nodes up")
            for arm in arms:
                await operator.wait_started(arm)
                bar.step(note=f"{arm} started up")
                await operator.activate(arm)
                bar.step(note=f"{arm} active")
            yield operator, pids | {"demo": os.getpid()}


async def run_demo(
    trials: int = 5,
    hgal: bool = False,
    skeleton: str = "synthetic",
    out_dir: str = "wamrt-demo",
    seed: int = 3,
    dual: bool = False,
) -> int:
    t_ = task("dual" if dual else "single")
    arms = tuple(a.arm for a in t_.arms)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    timings: dict[str, float] = {}
    state = out / "state"
    async with demo_rig(out, skeleton, seed, t_.name) as (op, procs):
        timings[f"start-up ({len(procs)} processes, driver start-up, Shift+Activate)"] = time.monotonic() - t_start
        what = (
            "two emulated WAMs (MuJoCo, one process each) + two WAM drivers"
            if dual
            else ("emulated WAM (MuJoCo) + WAM driver")
        )
        print(f"wamrt demo ({t_.name}-arm task): {what} + synthetic user + FSM + store + learner")
        faults: list[str] = []
        nominal, dt = await op.play_recovering(None, "the nominal run", faults)
        timings["nominal run"] = dt
        print(f"  nominal straight line:   {describe(nominal)}")
        runs = [("nominal", nominal)]
        t0 = time.monotonic()
        samples = []
        for k in range(trials):
            rec, dt = await op.play_recovering(None, f"correction {k + 1}", faults)
            samples.append(rec)
            runs.append((f"correction {k + 1}", rec))
            a = rec.arms[arms[0]]
            print(f"  correction {k + 1} ({dt:4.1f} s): {describe(rec)}, I_cut {a.cut}, I_con {a.connect}")
        timings[f"{trials} corrected runs"] = time.monotonic() - t0
        method: LearnMethod = "HGAL" if hgal else "HGL"
        t0 = time.monotonic()
        learned = await op.learn(method, [s.id for s in samples], t_.name)
        timings[f"learning ({method})"] = time.monotonic() - t0
        print(f"  learned with {method} from {len(samples)} samples: {learned.note}")
        replay, dt = await op.play_recovering(learned.id, "the replay", faults)
        timings["replay of the learned trajectory"] = dt
        runs.append(("learned, replayed", replay))
        print(f"  learned, replayed:       {describe(replay)}")
    plot = top_view(runs, learned, out / "demo.png", t_)
    timings["total"] = time.monotonic() - t_start
    print("  timings: " + "; ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    sample_rows = [
        {
            "id": s.id,
            "knocked": s.knocked,
            "reward": s.reward,
            "cut": s.arms[arms[0]].cut,
            "connect": s.arms[arms[0]].connect,
        }
        for s in samples
    ]
    report = {
        "task": t_.name,
        "control_period_s": PERIOD_S,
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
