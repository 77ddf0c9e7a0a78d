"""``wamrt emulate`` (emulated arms on socketcand), ``wamrt pendant``, ``wamrt sim pass`` and ``sim export-mjcf``."""

from __future__ import annotations

import argparse
import asyncio
import os

from wamrt import keys
from wamrt.arm.models import MODELS
from wamrt.config import ArmConfig, Config
from wamrt.errors import WamrtError
from wamrt.plugins import PLANTS

from .common import (
    add_tool_options,
    fifo_priority,
    float_range,
    host,
    int_range,
    key_chunk,
    load,
    port,
    probability,
    tool_bus,
)


def arm_spec(spec: str) -> ArmConfig:
    """``NAME[:MODEL]`` from the command line, validated like the config's ``[[arms]]``."""
    from wamrt.validation import convert

    name, _, model = spec.partition(":")
    return convert({"name": name, "model": model or "wam7w"}, ArmConfig, f"--arm {spec}")


def emulate_config(cfg: Config, args: argparse.Namespace) -> Config:
    """The configuration of a ``wamrt emulate`` process: one emulator node per arm, its own zenoh listener."""
    import msgspec.structs

    from wamrt.backends.emulator.node import DEFAULT_PORT
    from wamrt.config import NodeConfig
    from wamrt.session import tool_endpoints

    arms = [arm_spec(a) for a in args.arm] if args.arm else cfg.arms or [ArmConfig(name="arm1")]
    nodes = [NodeConfig(name="system", kind="system")]  # `wamrt nodes` lists the emulator too
    for i, arm in enumerate(arms):
        if arm.can.interface != "socketcand":
            raise WamrtError(
                f"arm {arm.name!r}: the emulator serves socketcand on loopback; a {arm.can.interface!r} bus "
                'cannot be reached from another process (use interface = "socketcand")'
            )
        port = int(arm.can.options.get("port", (args.port or DEFAULT_PORT) + i))
        options = {
            "arm": arm.name,
            "model": arm.model,
            "port": port,
            "channel": arm.can.channel,
            "start_in_estop": args.estop,
        }
        if args.log:
            options["log"] = args.log if len(arms) == 1 else f"{arm.name}-{args.log}"
        if len(arms) == 2:  # the dual-arm rig: both arms in one MuJoCo scene, facing each other
            options |= {"scene": "dual", "scene_arm": i + 1}
        elif getattr(args, "scene_arm", None):  # one arm of the dual rig, alone in this process
            options |= {"scene": "dual", "scene_arm": args.scene_arm, "scene_split": True}
        if args.viewer and i == 0:
            options["viewer"] = True
        if getattr(args, "fifo", None):
            options["fifo_priority"] = args.fifo
        if getattr(args, "wire", "loose") == "strict":
            options["bus_slack_s"] = 0.0
        if getattr(args, "heartbeat_ms", None):
            options["heartbeat_timeout_s"] = args.heartbeat_ms / 1e3
        if getattr(args, "loss", 0) or getattr(args, "corrupt", 0) or getattr(args, "delay", 0):
            options |= {
                "inject_loss": args.loss,
                "inject_corrupt": args.corrupt,
                "inject_delay": args.delay,
                "inject_delay_s": args.delay_ms / 1e3,
            }
        nodes.append(NodeConfig(name=f"emulator-{arm.name}", kind="emulator", backend=args.plant, options=options))
    listen = args.listen or ["tcp/127.0.0.1:7448"]
    connect = [e for e in (args.connect or tool_endpoints(cfg.zenoh)) if e not in listen]  # not itself
    zenoh_cfg = msgspec.structs.replace(cfg.zenoh, mode="peer", listen=listen, connect=connect)
    runtime = cfg.runtime
    if runtime.switch_interval_s is None:  # physics, CAN server and asyncio share the GIL (docs/runtime.md §7)
        runtime = msgspec.structs.replace(runtime, switch_interval_s=float(os.environ.get("WAMRT_EMU_SI", 2e-4)))
    return msgspec.structs.replace(cfg, zenoh=zenoh_cfg, arms=arms, nodes=nodes, runtime=runtime)


def cmd_emulate(args: argparse.Namespace) -> int:
    if args.viewer and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise WamrtError("--viewer needs a display (DISPLAY/WAYLAND_DISPLAY unset); try `wamrt sim pass --frames`")
    return host(emulate_config(load(args.config), args), args.verbose)


def cmd_pendant(args: argparse.Namespace) -> int:
    from wamrt.bus import Bus
    from wamrt.messages import PendantCommand, SafetyStatus

    cfg, zcfg = tool_bus(args)
    arm = args.arm or (cfg.arms[0].name if cfg.arms else "arm1")

    async def main() -> int:
        async with await Bus.open(zcfg, "a zenoh session to the emulator") as bus:
            key = keys.arm(cfg.rig, arm, "pendant")
            replies = await bus.get(key, SafetyStatus, payload=PendantCommand(action=args.action), timeout=2.0)
        if not replies:
            raise WamrtError(f"no emulated arm {arm!r} answered on {key} (is `wamrt emulate` running?)")
        (r,) = replies[:1]
        if r.msg is None:
            raise WamrtError(f"{key}: {r.error}")
        s = r.msg
        faults = f", faults: {', '.join(s.faults)}" if s.faults else ""
        print(f"arm {s.arm}: {s.mode} (display {s.display!r}{faults})")
        return 0

    return asyncio.run(main())


def cmd_sim_pass(args: argparse.Namespace) -> int:
    """A straight-line tool pass through the paper's scene in MuJoCo: B, path length, frames, top view."""
    from wamrt.backends.emulator.mujoco_model import dual_arm_scene, single_arm_scene
    from wamrt.backends.emulator.mujoco_plant import MujocoScene
    from wamrt.backends.emulator.render import FrameRecorder, top_view
    from wamrt.backends.emulator.task_pass import run_pass

    scene = MujocoScene(dual_arm_scene() if args.dual else single_arm_scene())
    start = scene.bottle_positions()
    recorder = FrameRecorder(scene, args.frames, fps=args.fps) if args.frames else None
    try:
        result = run_pass(scene, offset=args.offset, duration=args.duration, on_step=recorder)
    finally:
        if recorder is not None:
            recorder.close()
    print(
        f"tool pass at x = {0.5 + args.offset:.3f} m: B = {len(result.knocked)}"
        f" ({', '.join(result.knocked) or 'none knocked'}), path {result.path_length:.3f} m"
    )
    if recorder is not None:
        mp4 = recorder.write_mp4(f"{args.frames}/pass.mp4", fps=args.fps)
        print(f"{len(recorder.frames)} frames in {args.frames}" + (f", {mp4}" if mp4 else " (no MP4 writer)"))
    if args.plot:
        print(f"top view: {top_view(result.tool_path, result.bottles, start, result.knocked, args.plot)}")
    return 0


def cmd_sim_export_mjcf(args: argparse.Namespace) -> int:
    """The emulator's MuJoCo scene as MJCF (``python -m mujoco.viewer --mjcf OUT.xml`` opens it), written atomically."""
    from pathlib import Path

    from wamrt.backends.emulator.mujoco_model import build, dual_arm_scene, single_arm_scene
    from wamrt.files import atomic_write_bytes

    if args.scene_arm and not args.dual:
        raise WamrtError("--scene-arm is one arm of the dual-arm scene: add --dual")
    if args.dual and args.model != "wam7w":
        raise WamrtError("the dual-arm scene has two wam7w arms")
    out = Path(args.out)
    if out.exists() and not args.force:
        raise WamrtError(f"{out} exists (--force replaces it)")
    bottles = not args.no_bottles
    scene = (
        dual_arm_scene(args.timestep, bottles, only=f"arm{args.scene_arm}" if args.scene_arm else None)
        if args.dual
        else single_arm_scene(args.timestep, bottles, args.model)
    )
    spec = build(scene)
    spec.compile()  # what the emulator compiles: an invalid scene fails here, not in the viewer
    atomic_write_bytes(out, spec.to_xml().encode("utf-8"))
    what = ", ".join(a.name for a in scene.arms) + (
        f"; bottles {', '.join(b.name for b in scene.bottles)}" if scene.bottles else ""
    )
    print(
        f"{out}: {'dual' if args.dual else 'single'}-arm scene ({what}); view it: python -m mujoco.viewer --mjcf {out}"
    )
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    emulate = sub.add_parser("emulate", help="run emulated arms (pucks + safety module) on socketcand")
    emulate.add_argument("--config", metavar="FILE", help="config file: rig, zenoh, [[arms]]")
    emulate.add_argument("--arm", action="append", metavar="NAME[:MODEL]", help="arm to emulate (repeatable)")
    emulate.add_argument("--port", type=port, help="socketcand port of the first arm (default 29536)")
    emulate.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh listen endpoint")
    emulate.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to join")
    emulate.add_argument("--log", metavar="FILE", help="record the CAN traffic (.log, .asc, .blf)")
    emulate.add_argument("--estop", action="store_true", help="start with the E-stop pressed")
    emulate.add_argument("--plant", default="mujoco", help=f"physics plant ({PLANTS.known()})")
    emulate.add_argument("--viewer", action="store_true", help="open MuJoCo's viewer (needs a display)")
    emulate.add_argument(
        "--fifo", type=fifo_priority, metavar="PRIO", help="SCHED_FIFO priority of the physics and CAN threads"
    )
    emulate.add_argument("--loss", type=probability, default=0.0, metavar="P", help="fault injection: frames lost")
    emulate.add_argument(
        "--corrupt",
        type=probability,
        default=0.0,
        metavar="P",
        help="fault injection: frames damaged (receivers see error frames)",
    )
    emulate.add_argument(
        "--heartbeat-ms",
        type=float_range(0.0, 10_000.0, lo_open=True),
        metavar="MS",
        help="the safety module's heartbeat timeout (default 50; the real one's: < 100 ms)",
    )
    emulate.add_argument(
        "--scene-arm",
        type=int_range(1, 2),
        metavar="N",
        help="emulate arm N of the dual-arm scene alone, with its bottles (one process per arm)",
    )
    emulate.add_argument("--delay", type=probability, default=0.0, metavar="P", help="fault injection: frames delayed")
    emulate.add_argument(
        "--delay-ms", type=float_range(0.0, 1000.0), default=3.0, metavar="MS", help="how late a delayed frame is"
    )
    emulate.add_argument(
        "--wire",
        choices=["loose", "strict"],
        default="loose",
        help="CAN wire-time model: loose (an idle bus delivers at once) or strict (every frame at "
        "its transmit-complete time at 1 Mbit/s, as a real bus)",
    )
    emulate.set_defaults(func=cmd_emulate)

    pendant = sub.add_parser("pendant", help="press a pendant button on an emulated arm")
    pendant.add_argument(
        "action",
        choices=["idle", "activate", "estop", "release", "home"],
        help="a pendant button; home: put the (idle) emulated arm back at home by hand",
    )
    pendant.add_argument("--arm", type=key_chunk, help="arm name (default: the config's first arm, or arm1)")
    add_tool_options(pendant)
    pendant.set_defaults(func=cmd_pendant)

    sim = sub.add_parser("sim", help="runs in the MuJoCo scene without the CAN side")
    ssub = sim.add_subparsers(dest="sim_command", required=True, metavar="ACTION")
    spass = ssub.add_parser("pass", help="a straight-line tool pass along the task line: which bottles fall")
    spass.add_argument(
        "--offset", type=float_range(-1.0, 1.0), default=0.0, help="shift the line in x [m] (0.1: misses)"
    )
    spass.add_argument(
        "--duration",
        type=float_range(0.0, 600.0, lo_open=True),
        default=6.0,
        help="seconds of simulated time for the pass",
    )
    spass.add_argument("--dual", action="store_true", help="in the dual-arm scene")
    spass.add_argument("--frames", metavar="DIR", help="render PNG frames (and MP4 if a writer exists)")
    spass.add_argument("--fps", type=float_range(0.0, 1000.0, lo_open=True), default=10.0)
    spass.add_argument("--plot", metavar="PNG", help="write a top view of tool path and bottles")
    spass.set_defaults(func=cmd_sim_pass)

    export = ssub.add_parser("export-mjcf", help="write the emulator's MuJoCo scene (arms, table, bottles) as MJCF")
    export.add_argument("out", metavar="OUT.xml", help="the MJCF file to write")
    export.add_argument("--dual", action="store_true", help="the dual-arm scene (default: the single-arm one)")
    export.add_argument(
        "--scene-arm", type=int_range(1, 2), metavar="N", help="with --dual: arm N alone, with its bottles"
    )
    export.add_argument("--model", choices=list(MODELS), default="wam7w", help="the arm's model (single-arm scene)")
    export.add_argument("--no-bottles", action="store_true", help="the table and the arms only")
    export.add_argument(
        "--timestep", type=float_range(0.0, 0.01, lo_open=True), default=1e-3, help="the physics step [s]"
    )
    export.add_argument("--force", action="store_true", help="replace OUT.xml if it exists")
    export.set_defaults(func=cmd_sim_export_mjcf)
