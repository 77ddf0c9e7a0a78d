"""The ``wamrt`` command line: the daemon, monitoring tools, config checks, benchmarks and the demo.

Errors are one clear line on stderr (``wamrt: error: ...``); ``--verbose`` adds tracebacks and debug logs.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import os
import sys
import traceback
from collections.abc import Sequence

import msgspec

from wamrt import __version__, keys
from wamrt.config import ArmConfig, Config, load_config
from wamrt.errors import ConfigError, WamrtError
from wamrt.logs import setup_logging

EXIT_ERROR = 2


def _config(path: str | None) -> Config:
    return load_config(path or os.environ.get("WAMRT_CONFIG") or None)


def _tool_bus_config(args: argparse.Namespace) -> tuple[Config, object]:
    from wamrt.session import tool_config

    cfg = _config(args.config)
    return cfg, tool_config(cfg.zenoh, args.connect or None)


# -- commands --------------------------------------------------------------------------------------


def _host(cfg: Config, verbose: bool) -> int:
    """Run a runtime hosting *cfg*'s nodes until SIGTERM/SIGINT; its exit code."""
    from wamrt.runtime import Runtime
    from wamrt.session import init_zenoh_logging

    setup_logging(cfg.runtime.log_level, verbose=verbose)
    init_zenoh_logging()

    async def main() -> int:
        return await Runtime(cfg).run()

    return asyncio.run(main())


def cmd_run(args: argparse.Namespace) -> int:
    return _host(_config(args.config), args.verbose)


def cmd_echo(args: argparse.Namespace) -> int:
    from wamrt.bus import Bus

    cfg, zcfg = _tool_bus_config(args)
    key = keys.expand(cfg.rig, args.key)
    out = sys.stdout

    async def main() -> int:
        async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:  # type: ignore[arg-type]
            sub = bus.subscribe(key, None, maxsize=10_000)
            seen = 0
            deadline = asyncio.get_running_loop().time() + args.timeout if args.timeout else None
            while args.count is None or seen < args.count:
                remaining = None if deadline is None else deadline - asyncio.get_running_loop().time()
                if remaining is not None and remaining <= 0:
                    break
                try:
                    r = await sub.recv(timeout=remaining)
                except TimeoutError:
                    break
                body = msgspec.json.encode(r.msg).decode()
                out.write(f"{r.key} {body}\n")
                out.flush()
                seen += 1
            if sub.undecodable:
                print(f"wamrt: {sub.undecodable} undecodable payload(s) skipped", file=sys.stderr)
            return 0 if args.count is None or seen >= args.count else 1

    return asyncio.run(main())


def cmd_nodes(args: argparse.Namespace) -> int:
    from wamrt.bus import Bus
    from wamrt.messages import NodeState

    cfg, zcfg = _tool_bus_config(args)
    rig = args.rig or cfg.rig

    async def main() -> int:
        async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:  # type: ignore[arg-type]
            tokens = await bus.alive(keys.node_token(rig, "*"), timeout=args.timeout)
            replies = await bus.get(keys.node_state(rig, "*"), NodeState, timeout=args.timeout)
        states = {r.msg.node: r.msg for r in replies if r.msg is not None}
        alive = {t.rsplit("/", 1)[-1] for t in tokens}
        names = sorted(alive | set(states))
        if args.json:
            rows = [{"node": n, "alive": n in alive, "state": msgspec.to_builtins(states.get(n))} for n in names]
            print(msgspec.json.encode(rows).decode())
            return 0
        if not names:
            print(f"no live nodes on rig {rig!r}", file=sys.stderr)
            return 1
        print(
            f"{'NODE':<16} {'KIND':<14} {'PHASE':<11} {'ALIVE':<5} {'BEATS':>7} {'AGE s':>6} "
            f"{'RESTARTS':>8}  HOST:PID / LAST ERROR"
        )
        for n in names:
            s = states.get(n)
            if s is None:
                print(f"{n:<16} {'?':<14} {'?':<11} {'yes':<5}")
                continue
            where = (s.last_error or f"{s.host}:{s.pid}") + (f"  {s.status}" if s.status else "")
            print(
                f"{n:<16} {s.kind:<14} {s.phase:<11} {('yes' if n in alive else 'no'):<5} {s.beats:>7} "
                f"{s.beat_age_s:>6.2f} {s.restarts:>8}  {where}"
            )
        return 0

    return asyncio.run(main())


def cmd_config_check(args: argparse.Namespace) -> int:
    try:
        load_config(args.file)
    except ConfigError as err:
        print(err.report(), file=sys.stderr)
        return 1
    print(f"{args.file}: ok")
    return 0


def cmd_config_show(args: argparse.Namespace) -> int:
    cfg = load_config(args.file)
    print(msgspec.json.format(msgspec.json.encode(cfg)).decode())
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    import importlib
    import inspect

    bench = importlib.import_module(f"wamrt.bench.{args.what}")
    out = args.out or f"bench/results/{args.what}.json"
    kwargs: dict[str, object] = {"seconds": args.seconds} if args.seconds is not None else {}
    if args.count is not None:  # else the benchmark's own default (round trips, frames per round, ...)
        kwargs["count"] = args.count
    accepted = inspect.signature(bench.main).parameters
    for name in ("stress", "cpus", "wire", "setup", "fifo", "keep_awake"):
        value = getattr(args, name, None)
        if value is None or value is False:
            continue
        if name not in accepted:
            raise WamrtError(f"bench {args.what} has no --{name} option")
        kwargs[name] = value
    return int(bench.main(out=out, **kwargs))


def _arm_spec(spec: str) -> ArmConfig:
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

    arms = [_arm_spec(a) for a in args.arm] if args.arm else cfg.arms or [ArmConfig(name="arm1")]
    nodes = [NodeConfig(name="system", kind="system")]  # `wamrt status` lists the emulator too
    for i, arm in enumerate(arms):
        if arm.can.interface != "socketcand":
            raise WamrtError(
                f"arm {arm.name!r}: the emulator serves socketcand on loopback; a {arm.can.interface!r} bus "
                'cannot be reached from another process (use interface = "socketcand")'
            )
        port = int(arm.can.options.get("port", (args.port or DEFAULT_PORT) + i))
        options = {"arm": arm.name, "model": arm.model, "port": port, "channel": arm.can.channel,
                   "start_in_estop": args.estop}  # fmt: skip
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
            options |= {"inject_loss": args.loss, "inject_corrupt": args.corrupt, "inject_delay": args.delay,
                        "inject_delay_s": args.delay_ms / 1e3}  # fmt: skip
        nodes.append(NodeConfig(name=f"emulator-{arm.name}", kind="emulator", backend=args.plant, options=options))
    listen = args.listen or ["tcp/127.0.0.1:7448"]
    connect = [e for e in (args.connect or tool_endpoints(cfg.zenoh)) if e not in listen]  # not itself
    zenoh_cfg = msgspec.structs.replace(cfg.zenoh, mode="peer", listen=listen, connect=connect)
    runtime = cfg.runtime
    if runtime.switch_interval_s is None:  # physics, CAN server and asyncio share the GIL (runtime.md §7)
        runtime = msgspec.structs.replace(runtime, switch_interval_s=float(os.environ.get("WAMRT_EMU_SI", 2e-4)))
    return msgspec.structs.replace(cfg, zenoh=zenoh_cfg, arms=arms, nodes=nodes, runtime=runtime)


def cmd_idle_poll(args: argparse.Namespace) -> int:
    from wamrt import idlepoll

    return idlepoll.run(idlepoll.parse_cpus(args.cpus))


def cmd_emulate(args: argparse.Namespace) -> int:
    if args.viewer and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise WamrtError("--viewer needs a display (DISPLAY/WAYLAND_DISPLAY unset); try `wamrt sim pass --frames`")
    return _host(emulate_config(_config(args.config), args), args.verbose)


def cmd_pendant(args: argparse.Namespace) -> int:
    from wamrt.bus import Bus
    from wamrt.messages import PendantCommand, SafetyStatus

    cfg, zcfg = _tool_bus_config(args)
    arm = args.arm or (cfg.arms[0].name if cfg.arms else "arm1")

    async def main() -> int:
        async with await Bus.open(zcfg, "a zenoh session to the emulator") as bus:  # type: ignore[arg-type]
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
    print(f"tool pass at x = {0.5 + args.offset:.3f} m: B = {len(result.knocked)}"
          f" ({', '.join(result.knocked) or 'none knocked'}), path {result.path_length:.3f} m")  # fmt: skip
    if recorder is not None:
        mp4 = recorder.write_mp4(f"{args.frames}/pass.mp4", fps=args.fps)
        print(f"{len(recorder.frames)} frames in {args.frames}" + (f", {mp4}" if mp4 else " (no MP4 writer)"))
    if args.plot:
        print(f"top view: {top_view(result.tool_path, result.bottles, start, result.knocked, args.plot)}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from wamrt.rig.demo import run_demo

    setup_logging("warning", verbose=args.verbose)
    try:
        with contextlib.ExitStack() as stack:
            if args.keep_awake:
                from wamrt.idlepoll import keep_cores_awake

                stack.enter_context(keep_cores_awake())
            return asyncio.run(run_demo(trials=args.trials, hgal=args.hgal, skeleton=args.skeleton,
                                        out_dir=args.out, seed=args.seed, dual=args.dual))  # fmt: skip
    except asyncio.CancelledError:  # SIGINT / SIGTERM: the processes are stopped, the store is whole
        print("wamrt demo: interrupted; the emulator and the driver are stopped", file=sys.stderr)
        return 130


# -- parser ----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wamrt", description="Runtime for Barrett WAM arms that learn from people.")
    p.add_argument("--version", action="version", version=f"wamrt {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logs and tracebacks")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def tool(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--config", metavar="FILE", help="config file (default: $WAMRT_CONFIG or built-in)")
        sp.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint of the daemon")

    run = sub.add_parser("run", help="run the daemon (what systemd starts)")
    run.add_argument("--config", metavar="FILE", help="config file (default: $WAMRT_CONFIG or built-in)")
    run.set_defaults(func=cmd_run)

    echo = sub.add_parser("echo", help="print wamrt messages on a key expression")
    echo.add_argument("key", help="key expression, absolute (wamrt/...) or relative to the rig")
    echo.add_argument("--count", "-n", type=int, help="exit after N messages")
    echo.add_argument("--timeout", type=float, help="exit after this many seconds")
    tool(echo)
    echo.set_defaults(func=cmd_echo)

    nodes = sub.add_parser("nodes", help="list live nodes (liveliness tokens + their states)")
    nodes.add_argument("--rig", help="rig name (default: the config's)")
    nodes.add_argument("--timeout", type=float, default=1.0, help="query timeout in seconds")
    nodes.add_argument("--json", action="store_true", help="machine-readable output")
    tool(nodes)
    nodes.set_defaults(func=cmd_nodes)

    config = sub.add_parser("config", help="check or show a configuration")
    csub = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    check = csub.add_parser("check", help="validate a config file, printing every error")
    check.add_argument("file")
    check.set_defaults(func=cmd_config_check)
    show = csub.add_parser("show", help="print the effective configuration as JSON")
    show.add_argument("file", nargs="?")
    show.set_defaults(func=cmd_config_show)

    bench = sub.add_parser("bench", help="run a benchmark, print its figures and write JSON")
    bench.add_argument("what", choices=["bus", "control", "emulator", "physics", "loop", "oni", "learning", "tracker",
                                        "soak"])  # fmt: skip
    bench.add_argument("--count", type=int, help="round trips (bus), frames per round (oni), ...: the benchmark's unit")
    bench.add_argument("--seconds", type=float, help="duration of the timed run (default: 3 s; loop: 60 s)")
    bench.add_argument("--out", help="JSON output file (default bench/results/WHAT.json)")
    bench.add_argument("--stress", choices=["none", "cpu"], help="loop, emulator: a busy process per core beside it")
    bench.add_argument("--cpus", type=int, metavar="N", help="loop, emulator: pin every process to the first N cores")
    bench.add_argument("--wire", choices=["loose", "strict"], help="loop, emulator: the emulated bus's wire-time model")
    bench.add_argument("--setup", choices=["in-process", "across-processes", "both"],
                       help="loop, emulator: where the emulated arm runs (default both)")
    bench.add_argument("--fifo", type=int, metavar="PRIO",
                       help="loop: SCHED_FIFO priority of the loop and the emulator's threads (default 80 where "
                            "permitted, as deployed; 0: none)")
    bench.add_argument("--keep-awake", action="store_true",
                       help="loop, emulator: keep the cores awake meanwhile (wamrt idle-poll)")
    bench.set_defaults(func=cmd_bench)

    emulate = sub.add_parser("emulate", help="run emulated arms (pucks + safety module) on socketcand")
    emulate.add_argument("--config", metavar="FILE", help="config file: rig, zenoh, [[arms]]")
    emulate.add_argument("--arm", action="append", metavar="NAME[:MODEL]", help="arm to emulate (repeatable)")
    emulate.add_argument("--port", type=int, help="socketcand port of the first arm (default 29536)")
    emulate.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh listen endpoint")
    emulate.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to join")
    emulate.add_argument("--log", metavar="FILE", help="record the CAN traffic (.log, .asc, .blf)")
    emulate.add_argument("--estop", action="store_true", help="start with the E-stop pressed")
    emulate.add_argument("--plant", choices=["mujoco", "kinematic"], default="mujoco", help="physics plant")
    emulate.add_argument("--viewer", action="store_true", help="open MuJoCo's viewer (needs a display)")
    emulate.add_argument("--fifo", type=int, metavar="PRIO", help="SCHED_FIFO priority of the physics and CAN threads")
    emulate.add_argument("--loss", type=float, default=0.0, metavar="P", help="fault injection: frames lost")
    emulate.add_argument("--corrupt", type=float, default=0.0, metavar="P",
                         help="fault injection: frames damaged (receivers see error frames)")
    emulate.add_argument("--heartbeat-ms", type=float, metavar="MS",
                         help="the safety module's heartbeat timeout (default 50; the real one's: < 100 ms)")
    emulate.add_argument("--scene-arm", type=int, choices=[1, 2], metavar="N",
                         help="emulate arm N of the dual-arm scene alone, with its bottles (one process per arm)")
    emulate.add_argument("--delay", type=float, default=0.0, metavar="P", help="fault injection: frames delayed")
    emulate.add_argument("--delay-ms", type=float, default=3.0, metavar="MS", help="how late a delayed frame is")
    emulate.add_argument("--wire", choices=["loose", "strict"], default="loose",
                         help="CAN wire-time model: loose (an idle bus delivers at once) or strict (every frame at "
                              "its transmit-complete time at 1 Mbit/s, as a real bus)")
    emulate.set_defaults(func=cmd_emulate)

    idle = sub.add_parser("idle-poll", help="keep the cores awake (SCHED_IDLE spinners): no cold wake-ups for the loop",
                          description="See wamrt/idlepoll.py and docs/realtime.md: on a VM whose idle cores halt, "
                                      "a 500 Hz loop wakes to a cold core every cycle.")  # fmt: skip
    idle.add_argument("--cpus", metavar="LIST", help="cores to keep awake, e.g. 0,1 (default: every usable one)")
    idle.set_defaults(func=cmd_idle_poll)

    pendant = sub.add_parser("pendant", help="press a pendant button on an emulated arm")
    pendant.add_argument("action", choices=["idle", "activate", "estop", "release", "home"],
                         help="a pendant button; home: put the (idle) emulated arm back at home by hand")
    pendant.add_argument("--arm", help="arm name (default: the config's first arm, or arm1)")
    tool(pendant)
    pendant.set_defaults(func=cmd_pendant)

    sim = sub.add_parser("sim", help="runs in the MuJoCo scene without the CAN side")
    ssub = sim.add_subparsers(dest="sim_command", required=True, metavar="ACTION")
    spass = ssub.add_parser("pass", help="a straight-line tool pass along the task line: which bottles fall")
    spass.add_argument("--offset", type=float, default=0.0, help="shift the line in x [m] (0.1: misses)")
    spass.add_argument("--duration", type=float, default=6.0, help="seconds of simulated time for the pass")
    spass.add_argument("--dual", action="store_true", help="in the dual-arm scene")
    spass.add_argument("--frames", metavar="DIR", help="render PNG frames (and MP4 if a writer exists)")
    spass.add_argument("--fps", type=float, default=10.0)
    spass.add_argument("--plot", metavar="PNG", help="write a top view of tool path and bottles")
    spass.set_defaults(func=cmd_sim_pass)

    demo = sub.add_parser("demo", help="the main job on embedded defaults, no hardware needed")
    demo.add_argument("--trials", type=int, default=5, help="runs the synthetic user corrects")
    demo.add_argument("--hgal", action="store_true", help="learn with HGAL instead of HGL")
    demo.add_argument("--skeleton", choices=["synthetic", "oni"], default="synthetic",
                      help="oni: the user rendered to depth, 16zT-coded, recorded and tracked")
    demo.add_argument("--dual", action="store_true",
                      help="the dual-arm task: an emulator and a driver per arm")
    demo.add_argument("--seed", type=int, default=3)
    demo.add_argument("--out", default="wamrt-demo", help="directory for the demo's plots")
    demo.add_argument("--keep-awake", action="store_true",
                      help="keep the cores awake meanwhile (wamrt idle-poll): 500 Hz on a VM whose idle cores halt")
    demo.set_defaults(func=cmd_demo)

    from wamrt.cli import experiment, oni, samples
    from wamrt.cli import record as skeleton

    experiment.add_parsers(sub)
    oni.add_parsers(sub)
    samples.add_parsers(sub)
    skeleton.add_parsers(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as err:
        print(err.report(), file=sys.stderr)
        return EXIT_ERROR
    except WamrtError as err:
        if args.verbose:
            traceback.print_exc()
        print(f"wamrt: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 130
    except Exception as err:
        if args.verbose:
            traceback.print_exc()
        print(
            f"wamrt: internal error: {type(err).__name__}: {err} (run with --verbose for the traceback)",
            file=sys.stderr,
        )
        return 1


def entry() -> None:
    """The console script: :func:`main`, then exit without interpreter finalization.

    Everything wamrt opened is closed by then (zenoh sessions, CAN buses, files flushed). Finalizing the
    interpreter would still race zenoh's native threads, which drop Python objects late and abort the
    process ("FATAL: exception not rethrown") when Python has begun to shut down; a clean exit code
    matters (systemd, scripts), so the process ends here.
    """
    try:
        code = main()
    except BrokenPipeError:
        code = 0
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    logging.shutdown()
    os._exit(code)


if __name__ == "__main__":
    entry()
