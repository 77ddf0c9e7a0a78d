"""``wamrt bag record|play|info``: a session of the bus recorded to MCAP, replayed, described (docs/recording.md)."""

from __future__ import annotations

import argparse
import asyncio
import datetime
import shlex
import signal
import socket
import sys
from typing import Any

import msgspec

from wamrt import __version__, keys

from .common import add_tool_options, key_chunk, key_expr, positive_float, positive_int, tool_bus


def _say(line: str) -> None:
    print(f"wamrt: bag: {line}", file=sys.stderr, flush=True)


def _stop_on_signals() -> asyncio.Event:
    """An event set by SIGINT or SIGTERM (the command then finishes what it does, cleanly)."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    return stop


def cmd_record(args: argparse.Namespace) -> int:
    from wamrt import bag

    cfg, zcfg = tool_bus(args)
    exprs = [key_expr(keys.expand(cfg.rig, k), f"bag record {k!r}") for k in args.keys or ["wamrt/**"]]
    bag.check_target(args.out, args.force)
    metadata = {
        "rig": cfg.rig,
        "wamrt_version": __version__,
        "command": shlex.join(["wamrt", *sys.argv[1:]]),
        "key_expressions": " ".join(exprs),
        "host": socket.gethostname(),
        "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }

    async def main() -> bag.RecordResult:
        return await bag.record(
            zcfg,
            exprs,
            args.out,
            metadata,
            stop=_stop_on_signals(),
            seconds=args.seconds,
            count=args.count,
            force=args.force,
            chunk_bytes=int(args.chunk_kib * 1024),
            chunk_seconds=args.chunk_seconds,
            say=_say,
        )

    r = asyncio.run(main())
    _say(
        f"recorded {r.messages} messages on {r.channels} channel(s) in {r.seconds:.1f} s to {r.path} "
        f"({r.chunks} chunk(s)); {r.dropped} dropped, {r.undecodable} undecodable"
    )
    return 0


def cmd_play(args: argparse.Namespace) -> int:
    from wamrt import bag

    cfg, zcfg = tool_bus(args)
    bag.BagReader(args.file).check()
    # Relative --keys are relative to the rig the messages are played on.
    rig = args.rig or bag.recorded_rig(args.file) or cfg.rig
    filters = [key_expr(keys.expand(rig, k), f"bag play --keys {k!r}") for k in args.keys or []]

    async def main() -> bag.PlayResult:
        return await bag.play(
            zcfg,
            args.file,
            stop=_stop_on_signals(),
            rate=args.rate,
            loop=args.loop,
            key_filter=filters,
            rig=args.rig,
            say=_say,
        )

    r = asyncio.run(main())
    extra = f", {r.skipped} not matching --keys" if filters else ""
    passes = f" in {r.passes} passes" if r.passes > 1 else ""
    _say(f"played {r.played} messages{passes}; {r.bad} bad skipped{extra}")
    return 0


def _when(ns: int | None) -> str:
    if ns is None:
        return "-"
    return datetime.datetime.fromtimestamp(ns / 1e9, datetime.UTC).isoformat(timespec="milliseconds")


def cmd_info(args: argparse.Namespace) -> int:
    from wamrt import bag

    i = bag.info(args.file)
    if args.json:
        doc: dict[str, Any] = msgspec.to_builtins(i)
        doc["duration_s"] = i.duration_s
        print(msgspec.json.encode(doc).decode())
        return 0
    if i.complete:
        status = "complete"
    elif i.recording:
        status = f"being recorded now (a recorder has it open): {i.problem}"
    else:
        status = f"INCOMPLETE: {i.problem}; its complete chunks are read and played"
    meta = i.metadata.get(bag.METADATA_NAME, {})
    stats = i.metadata.get(bag.STATS_METADATA_NAME, {})
    print(f"file:      {i.path} ({i.size} bytes, {i.chunks} chunk(s))")
    print(f"status:    {status}")
    if meta:
        print(
            f"recorded:  rig {meta.get('rig', '?')}, wamrt {meta.get('wamrt_version', '?')}: {meta.get('command', '')}"
        )
    if stats:
        print(f"recorder:  {stats.get('dropped', '?')} dropped, {stats.get('undecodable', '?')} undecodable")
    print(f"start:     {_when(i.start_ns)}")
    print(f"end:       {_when(i.end_ns)}")
    print(f"duration:  {i.duration_s:.3f} s")
    print(f"messages:  {i.messages} on {len(i.channels)} channel(s)")
    if i.channels:
        width = max(len(c.topic) for c in i.channels)
        kind = max(len(c.type) for c in i.channels)
        print(f"\n{'TOPIC':<{width}}  {'TYPE':<{kind}}  {'COUNT':>7}")
        for c in i.channels:
            print(f"{c.topic:<{width}}  {c.type:<{kind}}  {c.messages:>7}")
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("bag", help="record the bus to an MCAP file, play one back, describe one")
    bag_sub = p.add_subparsers(dest="bag_command", required=True, metavar="ACTION")

    rec = bag_sub.add_parser("record", help="record every wamrt message on key expressions to MCAP")
    rec.add_argument(
        "keys", nargs="*", metavar="KEYEXPR", help="key expressions, absolute or relative to the rig (default wamrt/**)"
    )
    rec.add_argument(
        "-o", "--out", required=True, metavar="FILE.mcap", help="the recording (never replaced unless --force)"
    )
    rec.add_argument("--force", action="store_true", help="replace FILE if it exists")
    rec.add_argument("--seconds", type=positive_float, help="stop after this many seconds")
    rec.add_argument("--count", "-n", type=positive_int, help="stop after N messages")
    rec.add_argument(
        "--chunk-kib", type=positive_float, default=64.0, help="close a chunk (handed to the OS) at this many KiB"
    )
    rec.add_argument(
        "--chunk-seconds",
        type=positive_float,
        default=1.0,
        help="close a chunk when its first message is this old: the most a crash loses",
    )
    add_tool_options(rec)
    rec.set_defaults(func=cmd_record)

    play = bag_sub.add_parser("play", help="publish a recording's messages again, at their recorded timing")
    play.add_argument("file", metavar="FILE.mcap")
    play.add_argument("--rate", type=positive_float, default=1.0, help="playback speed (2: twice as fast)")
    play.add_argument(
        "--keys",
        action="append",
        metavar="KEYEXPR",
        help="play only keys this expression includes (after --rig; relative to the rig played on); repeatable",
    )
    play.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    play.add_argument("--rig", type=key_chunk, help="publish wamrt/<rig>/... keys on this rig instead")
    add_tool_options(play)
    play.set_defaults(func=cmd_play)

    inf = bag_sub.add_parser("info", help="a recording's channels, types, counts, duration, and whether it is complete")
    inf.add_argument("file", metavar="FILE.mcap")
    inf.add_argument("--json", action="store_true", help="machine-readable output")
    inf.set_defaults(func=cmd_info)
