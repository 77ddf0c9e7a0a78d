"""``wamrt record skeleton`` and ``wamrt oni hands|render``: skeleton streams and OpenNI recordings."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from typing import TYPE_CHECKING, Any

from wamrt.errors import WamrtError
from wamrt.progress import Progress

from .common import float_range, non_negative_int, positive_float, skill

if TYPE_CHECKING:
    from wamrt.drivers.skeleton.jsonl import JsonlRecorder


def _options(pairs: list[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise WamrtError(f"--option {pair!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def cmd_record(args: argparse.Namespace) -> int:
    from wamrt.drivers.skeleton.jsonl import JsonlRecorder

    recorder = JsonlRecorder(args.out)
    try:
        if args.source:
            _record_source(args, recorder)
        else:
            asyncio.run(_record_bus(args, recorder))
    except KeyboardInterrupt:  # Ctrl-C: how a recording from the bus ends
        recorder.close()
        raise
    except BaseException:  # a failed recording never replaces --out; what it got stays in its .part file
        kept = recorder.abort()
        where = f"; the {recorder.count} messages recorded are in {kept}" if kept else ""
        print(f"wamrt: {args.out} is left as it was{where}", file=sys.stderr)
        raise
    path = recorder.close()
    print(f"recorded {recorder.count} messages to {path}")
    return 0


def _record_source(args: argparse.Namespace, recorder: JsonlRecorder) -> None:
    from wamrt.drivers.skeleton.node import open_source

    source = open_source(args.source, _options(args.option))
    try:
        if not (math.isfinite(source.rate_hz) and source.rate_hz > 0):  # a step of 1/rate_hz would never end it
            raise WamrtError(f"skeleton source {args.source!r}: its rate {source.rate_hz!r} Hz is not positive")
        t, dt = 0.0, 1.0 / source.rate_hz
        start = time.monotonic()
        while not source.finished and (args.seconds is None or t < args.seconds):
            frame, events = source.step(t)
            for item in ([frame] if frame is not None else []) + events:
                recorder.write(item)
            t += dt
            if not args.fast:
                time.sleep(max(0.0, start + t - time.monotonic()))
    finally:
        source.close()


async def _record_bus(args: argparse.Namespace, recorder: JsonlRecorder) -> None:
    from wamrt import keys
    from wamrt.bus import Bus
    from wamrt.cli.common import tool_bus as _tool_bus_config
    from wamrt.messages import GestureEvent, SkeletonFrame

    cfg, zcfg = _tool_bus_config(args)
    async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
        sub = bus.subscribe(keys.skeleton(cfg.rig, "*"), SkeletonFrame | GestureEvent, maxsize=4096)
        end = None if args.seconds is None else time.monotonic() + args.seconds
        while end is None or time.monotonic() < end:
            try:
                r = await sub.recv(timeout=None if end is None else max(0.0, end - time.monotonic()))
            except TimeoutError:
                break
            if r.msg is not None:
                recorder.write(r.msg)


def cmd_hands(args: argparse.Namespace) -> int:
    from wamrt.drivers.skeleton.oni import OniError, OniReader
    from wamrt.drivers.skeleton.tracker import HandTracker

    try:
        with OniReader(args.file) as reader:
            node = reader.depth_node
            if node is None:
                raise WamrtError(f"{args.file}: no depth node")
            tracker = HandTracker(reader.camera(node), source=f"oni:{args.file}")
            rows: list[dict[str, Any]] = []
            bar = Progress(node.frame_count, f"tracking {args.file}", "frames")
            for f in reader.frames(node):
                bar.step()
                r = tracker.update(f.array(), f.timestamp_us * 1e-6)
                j = r.frame.joints
                row: dict[str, Any] = {
                    "frame": f.number,
                    "t_s": round(f.timestamp_us * 1e-6, 4),
                    "user": r.found,
                    "raised": r.right_hand_raised,
                    "gestures": [e.gesture for e in r.events],
                }
                for name in ("head", "right_hand", "left_hand"):
                    if name in j:
                        row[name] = [
                            round(j[name].x, 3),
                            round(j[name].y, 3),
                            round(j[name].z, 3),
                            round(j[name].confidence, 2),
                        ]
                rows.append(row)
    except OniError as err:
        raise WamrtError(str(err)) from None
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'frame':>5} {'t [s]':>7}  {'right hand (x, y, z m; conf)':<32} {'left hand':<32} gestures")
    for row in rows:

        def fmt(v: list[float] | None) -> str:
            return "-" if v is None else f"({v[0]:+.3f}, {v[1]:+.3f}, {v[2]:.3f}; {v[3]:.2f})"

        print(
            f"{row['frame']:>5} {row['t_s']:>7.3f}  {fmt(row.get('right_hand')):<32} {fmt(row.get('left_hand')):<32}"
            f" {' '.join(row['gestures'])}"
        )
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from wamrt.backends.user.body import BodyRenderer
    from wamrt.backends.user.synthetic import SyntheticUser
    from wamrt.drivers.skeleton.camera import DepthCamera
    from wamrt.drivers.skeleton.oni import OniWriter
    from wamrt.intervention.offline import simulate

    user = SyntheticUser(args.task, args.skill, args.seed)  # --skill: a preset or a familiarity, checked
    camera = DepthCamera()
    renderer = BodyRenderer(camera, seed=args.seed)
    n = 0
    bar = Progress(math.floor(args.seconds * 30.0 + 1e-9) + 1, f"rendering {args.out}", "frames")
    with OniWriter(args.out, camera, fps=30) as writer:
        for tick in simulate(user, fps=30.0, t_end=args.seconds):
            writer.write_depth(renderer.render(tick.frame), round(tick.t * 1e6))
            n += 1
            bar.step()
    bar.done()
    print(f"rendered {n} frames of a {user.skill.name} user ({args.task} task, seed {args.seed}) to {args.out}")
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    rec = sub.add_parser("record", help="record a stream to a file")
    rsub = rec.add_subparsers(dest="record_what", required=True, metavar="WHAT")
    sk = rsub.add_parser("skeleton", help="skeleton frames and gestures as JSON Lines")
    sk.add_argument("--out", required=True, metavar="FILE.jsonl")
    sk.add_argument(
        "--seconds", type=positive_float, help="stop after this long (default: until Ctrl-C or the source ends)"
    )
    sk.add_argument("--source", help="run this source here (synthetic, oni, jsonl, rendered) instead of the bus")
    sk.add_argument("--option", action="append", default=[], metavar="KEY=VALUE", help="the source's options")
    sk.add_argument("--fast", action="store_true", help="with --source: as fast as it goes, not in real time")
    sk.add_argument("--config", metavar="FILE", help="config file (default: $WAMRT_CONFIG or built-in)")
    sk.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint of the daemon")
    sk.set_defaults(func=cmd_record)


def add_oni_parsers(osub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    hands = osub.add_parser("hands", help="tracked hands and gestures per frame of a recording")
    hands.add_argument("file", metavar="FILE")
    hands.add_argument("--json", action="store_true")
    hands.set_defaults(func=cmd_hands)
    render = osub.add_parser("render", help="render a synthetic user's intervention into an .oni recording")
    render.add_argument("--out", required=True, metavar="FILE.oni")
    render.add_argument("--seconds", type=float_range(0.0, 600.0, lo_open=True), default=20.0)
    render.add_argument("--task", choices=["single", "dual"], default="single")
    render.add_argument("--skill", type=skill, default="practised", help="preset name or familiarity 0..1")
    render.add_argument("--seed", type=non_negative_int, default=0)
    render.set_defaults(func=cmd_render)
