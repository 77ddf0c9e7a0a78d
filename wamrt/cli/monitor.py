"""``wamrt echo``, ``topics``, ``hz`` and ``nodes``: watching a running rig, as ``ros2 topic`` habits expect."""

from __future__ import annotations

import argparse
import asyncio
import itertools
import sys
from typing import Any

import msgspec

from wamrt import keys

from .common import add_tool_options, key_chunk, key_expr, positive_float, positive_int, tool_bus


def field_of(msg: object, path: str) -> object:
    """The value at dotted *path* (``joints.q``, ``arms.0``) of a message's builtins; KeyError naming the part
    that is missing."""
    value: object = msgspec.to_builtins(msg)
    for part in path.split("."):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.lstrip("-").isdigit() and -len(value) <= int(part) < len(value):
            value = value[int(part)]
        else:
            raise KeyError(part)
    return value


def echo_record(key: str, msg: object, received: float, field: str | None) -> dict[str, object]:
    """One NDJSON record of ``wamrt echo --json``: the key, the receive time (Unix s), the type, the message
    (or the ``--field`` value)."""
    rec: dict[str, object] = {"key": key, "received": round(received, 6), "type": type(msg).__name__}
    if field is None:
        rec["message"] = msg
    else:
        rec["field"], rec["value"] = field, field_of(msg, field)
    return rec


def cmd_echo(args: argparse.Namespace) -> int:
    import time

    from wamrt.bus import Bus, Subscription
    from wamrt.messages import Message

    cfg, zcfg = tool_bus(args)
    key = key_expr(keys.expand(cfg.rig, args.key), f"echo {args.key!r}")
    count = 1 if args.once else args.count
    out = sys.stdout
    enc = msgspec.json.Encoder()

    async def main() -> int:
        async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
            sub: Subscription[Message] = bus.subscribe(key, None, maxsize=10_000)  # None: any wamrt message
            seen, missing, dropped = 0, set[str](), 0
            loop = asyncio.get_running_loop()
            deadline = loop.time() + args.timeout if args.timeout else None
            while count is None or seen < count:
                remaining = None if deadline is None else deadline - loop.time()
                if remaining is not None and remaining <= 0:
                    break
                try:
                    r = await sub.recv(timeout=remaining)
                except TimeoutError:
                    break
                if sub.dropped > dropped:  # said when it happens, not only at the end
                    print(f"wamrt: {sub.dropped - dropped} message(s) dropped (reader too slow)", file=sys.stderr)
                    dropped = sub.dropped
                try:
                    rec = echo_record(r.key, r.msg, time.time(), args.field)
                except KeyError as err:
                    kind = type(r.msg).__name__
                    if kind not in missing:
                        missing.add(kind)
                        print(
                            f"wamrt: {kind} on {r.key} has no field {args.field!r} (no {err.args[0]!r})",
                            file=sys.stderr,
                        )
                    continue
                if args.json:
                    out.write(enc.encode(rec).decode() + "\n")
                else:
                    body = enc.encode(rec["message"] if args.field is None else rec["value"]).decode()
                    out.write(f"{r.key} {body}\n")
                out.flush()
                seen += 1
            if sub.undecodable:
                print(f"wamrt: {sub.undecodable} undecodable payload(s) skipped", file=sys.stderr)
            if sub.dropped:
                print(f"wamrt: {sub.dropped} message(s) dropped in all", file=sys.stderr)
            return 0 if count is None or seen >= count else 1

    return asyncio.run(main())


class KeyStats:
    """Arrivals on one key: count, bytes, the message type, inter-arrival times (monotonic s)."""

    def __init__(self, kind: str) -> None:
        self.kind, self.count, self.bytes = kind, 0, 0
        self.times: list[float] = []

    def add(self, t: float, size: int) -> None:
        self.count += 1
        self.bytes += size
        self.times.append(t)

    def rate(self, span: float | None = None) -> float:
        """Messages per second: over the first to last arrival, or over *span* s when fewer than two came."""
        if len(self.times) >= 2 and self.times[-1] > self.times[0]:
            return (len(self.times) - 1) / (self.times[-1] - self.times[0])
        return self.count / span if span else 0.0

    def intervals(self) -> dict[str, float] | None:
        """min / mean / max / std of the inter-arrival times (s), None with fewer than two arrivals."""
        if len(self.times) < 2:
            return None
        gaps = [b - a for a, b in itertools.pairwise(self.times)]
        mean = sum(gaps) / len(gaps)
        std = (sum((g - mean) ** 2 for g in gaps) / len(gaps)) ** 0.5
        return {"min": min(gaps), "mean": mean, "max": max(gaps), "std": std}


async def _watch(args: argparse.Namespace, key: str, seconds: float, count: int | None) -> dict[str, KeyStats]:
    """Per key under *key*: what arrived in *seconds* (or until *count* messages on all keys)."""
    from wamrt.bus import Bus, Subscription
    from wamrt.messages import Message

    _, zcfg = tool_bus(args)
    stats: dict[str, KeyStats] = {}
    async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
        sub: Subscription[Message] = bus.subscribe(key, None, maxsize=100_000)
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        total = 0
        while count is None or total < count:
            remaining = end - loop.time()
            if remaining <= 0:
                break
            try:
                r = await sub.recv(timeout=remaining)
            except TimeoutError:
                break
            stats.setdefault(r.key, KeyStats(type(r.msg).__name__)).add(loop.time(), len(r.payload))
            total += 1
        if sub.undecodable:
            print(f"wamrt: {sub.undecodable} undecodable payload(s) skipped", file=sys.stderr)
        if sub.dropped:
            print(f"wamrt: {sub.dropped} message(s) dropped (the rates are low by as much)", file=sys.stderr)
    return stats


def cmd_topics(args: argparse.Namespace) -> int:
    cfg, _ = tool_bus(args)
    key = key_expr(keys.expand(cfg.rig, args.key), f"topics {args.key!r}")
    stats = asyncio.run(_watch(args, key, args.seconds, None))
    rows: list[dict[str, Any]] = [
        {"key": k, "type": s.kind, "count": s.count, "rate_hz": round(s.rate(args.seconds), 3), "bytes": s.bytes}
        for k, s in sorted(stats.items())
    ]
    if args.json:
        print(msgspec.json.encode(rows).decode())
        return 0
    if not rows:
        print(f"nothing published on {key} in {args.seconds:g} s", file=sys.stderr)
        return 1
    width = max(len(r["key"]) for r in rows)
    print(f"{'KEY':<{width}}  {'TYPE':<18} {'COUNT':>7} {'RATE Hz':>9} {'BYTES/msg':>9}")
    for r in rows:
        per = r["bytes"] // max(1, r["count"])
        print(f"{r['key']:<{width}}  {r['type']:<18} {r['count']:>7} {r['rate_hz']:>9.2f} {per:>9}")
    return 0


def cmd_hz(args: argparse.Namespace) -> int:
    cfg, _ = tool_bus(args)
    key = key_expr(keys.expand(cfg.rig, args.key), f"hz {args.key!r}")
    stats = asyncio.run(_watch(args, key, args.seconds, args.count))
    doc: dict[str, dict[str, Any]] = {
        k: {"type": s.kind, "count": s.count, "rate_hz": s.rate(args.seconds), "intervals_s": s.intervals()}
        for k, s in sorted(stats.items())
    }
    if args.json:
        print(msgspec.json.encode(doc).decode())
        return 0 if doc else 1
    if not doc:
        print(f"nothing published on {key} in {args.seconds:g} s", file=sys.stderr)
        return 1
    for k, d in doc.items():
        iv = d["intervals_s"]
        spread = (
            ""
            if iv is None
            else (
                f"  interval min {1e3 * iv['min']:.1f} / mean {1e3 * iv['mean']:.1f} / max {1e3 * iv['max']:.1f} ms, "
                f"std {1e3 * iv['std']:.1f} ms"
            )
        )
        print(f"{k}: {d['rate_hz']:.2f} Hz over {d['count']} messages{spread}")
    return 0


def cmd_nodes(args: argparse.Namespace) -> int:
    from wamrt.bus import Bus
    from wamrt.messages import NodeState

    cfg, zcfg = tool_bus(args)
    rig = args.rig or cfg.rig

    async def main() -> int:
        async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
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


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    echo = sub.add_parser("echo", help="print wamrt messages on a key expression")
    echo.add_argument("key", help="key expression, absolute (wamrt/...) or relative to the rig")
    echo.add_argument("--count", "-n", type=positive_int, help="exit after N messages")
    echo.add_argument("--once", action="store_true", help="exit after the first message (--count 1)")
    echo.add_argument("--field", metavar="PATH", help="print only this field, dotted (e.g. phase, q.0)")
    echo.add_argument(
        "--json", action="store_true", help="NDJSON: one {key, received, type, message|value} object per line"
    )
    echo.add_argument("--timeout", type=positive_float, help="exit after this many seconds")
    add_tool_options(echo)
    echo.set_defaults(func=cmd_echo)

    topics = sub.add_parser("topics", help="the keys in use: message type, count and rate, watched for a while")
    topics.add_argument("key", nargs="?", default="wamrt/**", help="key expression to watch (default wamrt/**)")
    topics.add_argument("--seconds", type=positive_float, default=2.0, help="how long to watch")
    topics.add_argument("--json", action="store_true", help="machine-readable output")
    add_tool_options(topics)
    topics.set_defaults(func=cmd_topics)

    hz = sub.add_parser("hz", help="the publishing rate on a key (expression) and the spread of its intervals")
    hz.add_argument("key", help="key expression, absolute (wamrt/...) or relative to the rig")
    hz.add_argument("--seconds", type=positive_float, default=5.0, help="how long to measure")
    hz.add_argument("--count", "-n", type=positive_int, help="stop after N messages")
    hz.add_argument("--json", action="store_true", help="machine-readable output")
    add_tool_options(hz)
    hz.set_defaults(func=cmd_hz)

    nodes = sub.add_parser("nodes", help="list live nodes (liveliness tokens + their states)")
    nodes.add_argument("--rig", type=key_chunk, help="rig name (default: the config's)")
    nodes.add_argument("--timeout", type=positive_float, default=1.0, help="query timeout in seconds")
    nodes.add_argument("--json", action="store_true", help="machine-readable output")
    add_tool_options(nodes)
    nodes.set_defaults(func=cmd_nodes)
