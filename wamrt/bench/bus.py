"""``wamrt bench bus``: wamrt's bus layer against raw zenoh-python, between two processes, in one run.

For each mode an echo child (:mod:`wamrt.bench.echo`) listens on its own loopback TCP port and this
process connects to it as a zenoh client. Latency: ``count`` round trips of a typed
``Ping(seq, t_ns, pad="x"*150)``, one at a time (``raw``: zenoh callback → ``SimpleQueue`` → main thread;
``wamrt``: ``Publisher.put`` → ``await Subscription.recv()``), in alternating rounds (raw, wamrt, raw, ...)
because the VM is noisy; the figures are medians of the per-round percentiles. Throughput: ``Ping``
messages are put on ``bench/flood`` as fast as possible for ``seconds`` with ``CongestionControl.BLOCK``,
then the child reports how many it received and between which arrival times (the receiver-side rate).

Targets (issue): the wamrt layer adds < 50 µs to the p50 round trip and sustains >= 50,000 typed
messages/s between processes.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import os
import platform
import queue
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from wamrt.bus import Bus
from wamrt.config import ZenohConfig
from wamrt.errors import WamrtError
from wamrt.messages import Ping, encoding_of
from wamrt.session import open_session, tool_config

from .echo import COUNT, FLOOD, PING, PONG

MODES = ("raw", "wamrt")
LABELS = {"raw": "raw zenoh", "wamrt": "wamrt bus"}
PAD = "x" * 150
WARMUP = 200
TARGET_ADDED_P50_US = 50.0
TARGET_RATE = 50_000.0
READY_TIMEOUT_S = 20.0
RTT_TIMEOUT_S = 1.0  # one round trip taking longer than this counts as lost
FLOOD_BATCH = 500  # puts between clock reads in the flood loop

_perf = time.perf_counter_ns


# -- helpers ---------------------------------------------------------------------------------------
def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def percentiles(samples_us: list[float]) -> dict[str, float]:
    """p50/p90/p99 (linear interpolation) and max of round-trip samples, in µs."""
    xs = sorted(samples_us)
    if not xs:
        raise WamrtError("no round trip completed")

    def q(p: float) -> float:
        pos = p * (len(xs) - 1)
        lo = int(pos)
        hi = min(lo + 1, len(xs) - 1)
        return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)

    return {"p50": q(0.50), "p90": q(0.90), "p99": q(0.99), "max": xs[-1]}


def query_count(session: zenoh.Session, reset: bool = False) -> dict[str, Any]:
    """What the echo child received on the flood key (blocking; a few hundred µs)."""
    for reply in session.get(COUNT + ("?reset" if reset else ""), timeout=5.0):
        if reply.ok is not None:
            return dict(json.loads(reply.ok.payload.to_bytes()))
        raise WamrtError(f"{COUNT}: {reply.err.payload.to_string()}")
    raise WamrtError(f"{COUNT}: no reply from the echo process")


def wait_delivered(poll: Callable[[], dict[str, Any]], sent: int, timeout: float = 10.0) -> dict[str, Any]:
    """Poll the child's counter until it has accounted for every sent message or stops moving."""
    deadline = time.monotonic() + timeout
    last = poll()
    while time.monotonic() < deadline:
        if last["count"] + last.get("dropped", 0) >= sent:
            return last
        time.sleep(0.2)
        now = poll()
        if now["count"] == last["count"]:
            return now
        last = now
    return last


def flood_result(sent: int, elapsed: float, got: dict[str, Any]) -> dict[str, Any]:
    count = int(got["count"])
    span = float(got["last"]) - float(got["first"])
    return {
        "sent": sent,
        "sender_rate": sent / elapsed if elapsed > 0 else 0.0,
        "delivered": count,
        "dropped_by_receiver": int(got.get("dropped", 0)),
        "lost": sent - count,
        "receiver_rate": (count - 1) / span if count > 1 and span > 0 else 0.0,
        "receiver_span_s": span,
    }


# -- the echo child ----------------------------------------------------------------------------------
class Child:
    """One ``python -m wamrt.bench.echo`` process; always stopped by :meth:`stop`."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "wamrt.bench.echo", "--mode", mode, "--listen", self.endpoint],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> None:
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        deadline = time.monotonic() + timeout
        seen = b""
        while b"ready\n" not in seen:
            left = deadline - time.monotonic()
            if left <= 0:
                raise WamrtError(f"echo child ({self.mode}) not ready after {timeout:.0f} s")
            readable, _, _ = select.select([fd], [], [], left)
            if readable:
                chunk = os.read(fd, 4096)
                if not chunk:
                    rc = self.proc.wait(timeout=5)
                    raise WamrtError(f"echo child ({self.mode}) exited with {rc} before it was ready")
                seen += chunk

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            if self.proc.stdin is not None:
                self.proc.stdin.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@contextlib.contextmanager
def children() -> Iterator[dict[str, Child]]:
    """Both echo children, started together and stopped whatever happens."""
    started: dict[str, Child] = {}
    try:
        for mode in MODES:
            started[mode] = Child(mode)
        for child in started.values():
            child.wait_ready()
        yield started
    finally:
        for child in started.values():
            child.stop()


# -- raw zenoh-python side ---------------------------------------------------------------------------
class RawSide:
    """Plain zenoh-python: a callback subscriber feeding a ``SimpleQueue`` read by the main thread."""

    def __init__(self, endpoint: str) -> None:
        self.session = open_session(tool_config(ZenohConfig(), connect=[endpoint]), "bench raw session")
        self._pongs: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        put = self._pongs.put
        self._sub = self.session.declare_subscriber(PONG, lambda s: put(s.payload.to_bytes()))
        self._pub = self.session.declare_publisher(PING)
        self._enc = msgspec.json.Encoder()
        self._seq = 0

    def _round_trip(self, timeout: float) -> float | None:
        """One ping → pong in µs, or ``None`` if the pong did not come within *timeout*."""
        self._seq += 1
        payload = self._enc.encode(Ping(seq=self._seq, t_ns=_perf(), pad=PAD))
        get = self._pongs.get
        t0 = _perf()
        self._pub.put(payload)
        try:
            while get(timeout=timeout) != payload:  # a late pong of an earlier, timed-out ping
                pass
        except queue.Empty:
            return None
        return (_perf() - t0) / 1000.0

    def rtts(self, count: int, warmup: int = WARMUP) -> tuple[list[float], int]:
        _warm_up(lambda: self._round_trip(0.2), warmup)
        out: list[float] = []
        lost = 0
        for _ in range(count):
            rtt = self._round_trip(RTT_TIMEOUT_S)
            if rtt is None:
                lost += 1
            else:
                out.append(rtt)
        return out, lost

    def flood(self, seconds: float) -> dict[str, Any]:
        pub = self.session.declare_publisher(FLOOD, congestion_control=zenoh.CongestionControl.BLOCK)
        try:
            query_count(self.session, reset=True)
            payload = self._enc.encode(Ping(seq=1, t_ns=_perf(), pad=PAD))
            put = pub.put
            sent = 0
            start = time.perf_counter()
            end = start + seconds
            while True:
                for _ in range(FLOOD_BATCH):
                    put(payload)
                sent += FLOOD_BATCH
                if time.perf_counter() >= end:
                    break
            elapsed = time.perf_counter() - start
            got = wait_delivered(lambda: query_count(self.session), sent)
        finally:
            pub.undeclare()
        return flood_result(sent, elapsed, got)

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._sub.undeclare()
            self._pub.undeclare()
        with contextlib.suppress(zenoh.ZError):
            self.session.close()


def _warm_up(trip: Callable[[], float | None], n: int, limit_s: float = 15.0) -> None:
    """*n* successful round trips (the first ones also wait for the declarations to propagate)."""
    deadline = time.monotonic() + limit_s
    ok = 0
    while ok < n:
        if trip() is not None:
            ok += 1
        elif time.monotonic() > deadline:
            raise WamrtError(f"no echo after {limit_s:.0f} s of warm-up")


# -- wamrt bus side ----------------------------------------------------------------------------------
class WamrtSide:
    """wamrt's typed bus on an asyncio loop: ``Publisher.put`` then ``await Subscription.recv()``."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._sub = bus.subscribe(PONG, Ping)
        self._pub = bus.publisher(PING, Ping)
        self._seq = 0

    @classmethod
    async def open(cls, endpoint: str) -> WamrtSide:
        bus = await Bus.open(tool_config(ZenohConfig(), connect=[endpoint]), "bench wamrt session")
        return cls(bus)

    async def _warm_up(self, n: int, limit_s: float = 15.0) -> None:
        deadline = time.monotonic() + limit_s
        ok = 0
        while ok < n:
            self._seq += 1
            seq = self._seq
            self._pub.put(Ping(seq=seq, t_ns=_perf(), pad=PAD))
            try:
                while (await self._sub.recv(timeout=0.2)).msg.seq != seq:
                    pass
                ok += 1
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise WamrtError(f"no echo after {limit_s:.0f} s of warm-up") from None

    async def rtts(self, count: int, warmup: int = WARMUP) -> tuple[list[float], int]:
        await self._warm_up(warmup)
        sub, pub = self._sub, self._pub
        out: list[float] = []
        # No per-recv timeout (that would time asyncio.timeout too): one deadline for the whole round.
        async with asyncio.timeout(10.0 + count * 0.01):
            for _ in range(count):
                self._seq += 1
                seq = self._seq
                msg = Ping(seq=seq, t_ns=_perf(), pad=PAD)
                t0 = _perf()
                pub.put(msg)
                while (await sub.recv()).msg.seq != seq:
                    pass
                out.append((_perf() - t0) / 1000.0)
        return out, 0

    async def flood(self, seconds: float) -> dict[str, Any]:
        session = self.bus.session
        pub = self.bus.publisher(FLOOD, Ping, congestion_control=zenoh.CongestionControl.BLOCK)
        try:
            await asyncio.to_thread(query_count, session, True)
            put = pub.put
            seq = 0
            start = time.perf_counter()
            end = start + seconds
            # Blocks the loop for the whole run on purpose: nothing else runs here, and BLOCK puts may wait.
            while True:
                for _ in range(FLOOD_BATCH):
                    seq += 1
                    put(Ping(seq=seq, t_ns=_perf(), pad=PAD))
                if time.perf_counter() >= end:
                    break
            elapsed = time.perf_counter() - start
            got = await asyncio.to_thread(wait_delivered, lambda: query_count(session), seq)
        finally:
            pub.close()
        return flood_result(seq, elapsed, got)


# -- the run -------------------------------------------------------------------------------------------
def _median_figures(rounds: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.median(r[k] for r in rounds) for k in ("p50", "p90", "p99", "max")}


def run(count: int, seconds: float, rounds: int, flood_rounds: int) -> dict[str, Any]:
    """Measure everything; returns the result document (see :func:`main`)."""
    payload_bytes = len(msgspec.json.encode(Ping(seq=count, t_ns=time.perf_counter_ns(), pad=PAD)))
    lat: dict[str, list[dict[str, float]]] = {m: [] for m in MODES}
    lost: dict[str, int] = dict.fromkeys(MODES, 0)
    flood: dict[str, list[dict[str, Any]]] = {m: [] for m in MODES}
    t_start = time.monotonic()
    with children() as kids, asyncio.Runner() as runner:
        raw = RawSide(kids["raw"].endpoint)
        wam: WamrtSide | None = None
        try:
            wam = runner.run(WamrtSide.open(kids["wamrt"].endpoint))
            for i in range(rounds):
                for mode in MODES:
                    gc.collect()
                    if mode == "raw":
                        samples, n_lost = raw.rtts(count)
                    else:
                        samples, n_lost = runner.run(wam.rtts(count))
                    lat[mode].append(percentiles(samples))
                    lost[mode] += n_lost
                    print(
                        f"  round {i + 1}/{rounds} {LABELS[mode]:<9}  p50 {lat[mode][-1]['p50']:7.1f} µs"
                        f"  p99 {lat[mode][-1]['p99']:7.1f} µs",
                        flush=True,
                    )
            for i in range(flood_rounds):
                for mode in MODES:
                    gc.collect()
                    res = raw.flood(seconds) if mode == "raw" else runner.run(wam.flood(seconds))
                    flood[mode].append(res)
                    print(
                        f"  flood {i + 1}/{flood_rounds} {LABELS[mode]:<9}  sent {res['sent']:>9,}"
                        f"  delivered {res['delivered']:>9,}  {res['receiver_rate']:>11,.0f} msg/s",
                        flush=True,
                    )
        finally:
            raw.close()
            if wam is not None:
                runner.run(wam.bus.close())

    latency = {
        m: {**_median_figures(lat[m]), "lost": lost[m], "rounds": lat[m], "samples_per_round": count}
        for m in MODES
    }
    throughput: dict[str, Any] = {}
    for m in MODES:
        best = sorted(flood[m], key=lambda r: r["receiver_rate"])[len(flood[m]) // 2]  # the median run
        throughput[m] = {
            **best,
            "receiver_rate_median": statistics.median(r["receiver_rate"] for r in flood[m]),
        }
        throughput[m]["runs"] = flood[m]
    added = latency["wamrt"]["p50"] - latency["raw"]["p50"]
    raw_rate = throughput["raw"]["receiver_rate_median"]
    wam_rate = throughput["wamrt"]["receiver_rate_median"]
    return {
        "benchmark": "bus",
        "timestamp": datetime.now(UTC).isoformat(timespec="seconds"),
        "host": {
            "python": platform.python_version(),
            "zenoh": _version("eclipse-zenoh"),
            "msgspec": _version("msgspec"),
            "wamrt": _version("wamrt"),
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
        },
        "params": {
            "count": count,
            "rounds": rounds,
            "warmup": WARMUP,
            "flood_seconds": seconds,
            "flood_rounds": flood_rounds,
            "payload_bytes": payload_bytes,
            "encoding": encoding_of(Ping),
            "transport": "tcp/127.0.0.1, client -> peer",
            "flood_congestion_control": "BLOCK",
        },
        "latency_us": latency,
        "added_p50_us": added,
        "added_p50_us_per_round": [
            w["p50"] - r["p50"] for r, w in zip(lat["raw"], lat["wamrt"], strict=True)
        ],
        "added_p99_us": latency["wamrt"]["p99"] - latency["raw"]["p99"],
        "throughput": throughput,
        "throughput_ratio": wam_rate / raw_rate if raw_rate > 0 else 0.0,
        "targets": {
            "added_p50_us_below": TARGET_ADDED_P50_US,
            "wamrt_msgs_per_s_at_least": TARGET_RATE,
            "added_p50_met": added < TARGET_ADDED_P50_US,
            "throughput_met": wam_rate >= TARGET_RATE and throughput["wamrt"]["lost"] == 0,
        },
        "duration_s": time.monotonic() - t_start,
    }


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def report(doc: dict[str, Any]) -> str:
    """The figures as a readable table."""
    p, lat, thr, tg = doc["params"], doc["latency_us"], doc["throughput"], doc["targets"]
    lines = [
        "",
        f"round trip: {p['count']} x {p['rounds']} rounds, Ping {p['payload_bytes']} B JSON, "
        f"{p['transport']} (median of per-round percentiles)",
        f"  {'':<10} {'p50 µs':>9} {'p90 µs':>9} {'p99 µs':>9} {'max µs':>9}  {'lost':>4}  per-round p50",
    ]
    for m in MODES:
        r = lat[m]
        per = " / ".join(f"{x['p50']:.0f}" for x in r["rounds"])
        lines.append(
            f"  {LABELS[m]:<10} {r['p50']:9.1f} {r['p90']:9.1f} {r['p99']:9.1f} {r['max']:9.0f}"
            f"  {r['lost']:>4}  {per}"
        )
    ok = "met" if tg["added_p50_met"] else "MISSED"
    lines += [
        f"  added by wamrt: p50 {doc['added_p50_us']:+.1f} µs"
        f" (target < {tg['added_p50_us_below']:.0f}: {ok}), p99 {doc['added_p99_us']:+.1f} µs",
        "",
        f"throughput: {p['flood_seconds']:g} s flood x {p['flood_rounds']}, CongestionControl.BLOCK, "
        "receiver-side rate (first -> last arrival)",
        f"  {'':<10} {'sent':>10} {'sent/s':>10} {'delivered':>10} {'lost':>8} {'buf drop':>8}"
        f" {'recv msg/s':>11}",
    ]
    for m in MODES:
        t = thr[m]
        lines.append(
            f"  {LABELS[m]:<10} {t['sent']:>10,} {t['sender_rate']:>10,.0f} {t['delivered']:>10,}"
            f" {t['lost']:>8,} {t['dropped_by_receiver']:>8,}"
            f" {t['receiver_rate_median']:>11,.0f}"
        )
    ok = "met" if tg["throughput_met"] else "MISSED"
    lines += [
        f"  wamrt/raw: {doc['throughput_ratio']:.2f}; wamrt {thr['wamrt']['receiver_rate_median']:,.0f} msg/s"
        f" (target >= {tg['wamrt_msgs_per_s_at_least']:,.0f} with nothing lost: {ok})",
        f"  ({doc['duration_s']:.1f} s in all)",
    ]
    return "\n".join(lines)


def write_json(doc: dict[str, Any], out: str) -> Path:
    """Write *doc* to *out* atomically (temp file in the same directory, then ``os.replace``)."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def main(
    count: int = 5000,
    seconds: float = 3.0,
    out: str = "bench/results/bus.json",
    rounds: int = 3,
    flood_rounds: int = 1,
) -> int:
    """Run the benchmark, print the figures, write the JSON to *out*; 0 when it ran (targets or not)."""
    if count < 1 or seconds <= 0 or rounds < 1 or flood_rounds < 1:
        raise WamrtError("bench bus needs count >= 1, seconds > 0, rounds >= 1 and flood_rounds >= 1")
    print("wamrt bench bus: raw zenoh-python vs wamrt's bus, two processes over tcp/127.0.0.1", flush=True)
    doc = run(count, seconds, rounds, flood_rounds)
    print(report(doc))
    path = write_json(doc, out)
    print(f"wrote {path}")
    return 0
