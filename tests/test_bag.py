"""``wamrt bag``: a session recorded from a real daemon to MCAP, read with the ``mcap`` library, played back,
a recorder killed mid-session, bad input; and the ``mcap`` skeleton source (docs/recording.md)."""

from __future__ import annotations

import asyncio
import itertools
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import pytest
from conftest import Daemon, env_for_child
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from wamrt import __version__
from wamrt.bag import BagReader, BagWriter, MessageCheck, json_schema
from wamrt.bus import Bus, Publisher
from wamrt.config import ZenohConfig
from wamrt.drivers.skeleton.node import open_source
from wamrt.messages import GestureEvent, NodeState, Ping, SkeletonFrame, SkeletonJoint
from wamrt.session import tool_config

KEY = "wamrt/test/bagtest/ping"
SOURCE = "mcap"  # the built-in skeleton source


def _wamrt(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "wamrt", *args], capture_output=True, text=True, timeout=timeout, env=env_for_child()
    )


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "wamrt", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env_for_child(),
    )


def _start_recorder(d: Daemon, out: Path, *extra: str) -> subprocess.Popen[str]:
    """``wamrt bag record alive/** bagtest/**``, returned once it has subscribed (its first stderr line)."""
    proc = _start("bag", "record", "alive/**", "bagtest/**", "-o", str(out), "--config", str(d.config), *extra)
    assert proc.stderr is not None
    line = proc.stderr.readline()
    assert line.startswith("wamrt: bag: recording wamrt/test/alive/** wamrt/test/bagtest/**"), line + proc.stderr.read()
    return proc


def _bus(d: Daemon) -> Any:
    return Bus.open(tool_config(ZenohConfig(listen=[d.endpoint])))


async def _until(cond: Any, what: str, timeout: float = 15.0) -> None:
    """Wait for *cond()* to hold, checking every 20 ms; fail after *timeout*."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


async def _matched(pub: Publisher[Any]) -> None:
    await _until(lambda: pub._zpub.matching_status.matching, f"a subscriber of {pub.key}")


def _readable(path: Path) -> list[Any]:
    """The messages a streaming read of *path* gets now (a file being written: its complete chunks)."""
    try:
        return list(BagReader(path).messages())
    except Exception:  # not even the header written yet
        return []


def _pings(path: Path) -> list[Ping]:
    check = MessageCheck()
    return [m for m in (check.decode(x) for x in _readable(path)) if isinstance(m, Ping)]


GAPS_S = (0.05, 0.6, 0.2, 0.01)  # between the pings sent: their order must survive playback


async def _send_pings(d: Daemon, out: Path) -> list[Ping]:
    async with await _bus(d) as bus:
        pub = bus.publisher(KEY, Ping)
        await _matched(pub)
        sent = [Ping(seq=i, t_ns=i * 10, pad="x" * i) for i in range(len(GAPS_S) + 1)]
        for i, msg in enumerate(sent):
            pub.put(msg)
            if i < len(GAPS_S):
                await asyncio.sleep(GAPS_S[i])  # the spacing recorded, not a synchronisation
        await _until(lambda: len(_pings(out)) == len(sent), "the recorder to write every ping")
    return sent


def test_record_read_with_mcap_then_play(start_daemon, tmp_path: Path) -> None:
    d = start_daemon()
    out = tmp_path / "session.mcap"
    rec = _start_recorder(d, out, "--chunk-seconds", "0.1")
    sent = asyncio.run(_send_pings(d, out))
    asyncio.run(_until(lambda: any(m.topic.endswith("/state") for m in _readable(out)), "a heartbeat recorded"))
    rec.send_signal(signal.SIGINT)
    assert rec.wait(20) == 0
    err = rec.stderr.read() if rec.stderr else ""
    assert "0 dropped, 0 undecodable" in err and "Traceback" not in err, err

    # The mcap library reads it with its summary: channels, JSON schemas, metadata, messages.
    with out.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert KEY in topics and "wamrt/test/alive/system/state" in topics
        for c in topics.values():
            assert c.message_encoding == "json"
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "jsonschema" and schema.name.startswith("wamrt.")
            doc = json.loads(schema.data)
            assert doc["type"] == "object" and "properties" in doc
        assert summary.schemas[topics[KEY].schema_id].name == "wamrt.Ping"
        assert summary.schemas[topics[KEY].schema_id].data == json_schema(Ping)
        (meta,) = [m for m in reader.iter_metadata() if m.name == "wamrt"]
        assert meta.metadata["rig"] == "test" and meta.metadata["wamrt_version"] == __version__
        assert meta.metadata["command"].startswith("wamrt bag record 'alive/**' 'bagtest/**' -o")
        got, heartbeats, times = [], [], []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert message.publish_time == message.log_time
            times.append(message.log_time)
            if channel.topic == KEY:
                got.append(msgspec.json.decode(message.data, type=Ping))
            elif schema is not None and schema.name == "wamrt.NodeState":
                heartbeats.append(msgspec.json.decode(message.data, type=NodeState))
        assert got == sent
        assert heartbeats and heartbeats[0].node == "system"
        assert times == sorted(times)  # receive times never go back
        assert summary.statistics.message_count == len(times)

    info = _wamrt("bag", "info", str(out))
    assert info.returncode == 0, info.stderr
    assert "status:    complete" in info.stdout
    assert any(line.split()[:3] == [KEY, "wamrt.Ping", str(len(sent))] for line in info.stdout.splitlines())

    # Played back on another rig, only the pings: in order, equal, spaced as recorded (ranked, not timed).
    async def play() -> tuple[list[Ping], list[float], str]:
        async with await _bus(d) as bus:
            sub = bus.subscribe("wamrt/other/bagtest/**", Ping)
            proc = _start(
                "bag",
                "play",
                str(out),
                "--rig",
                "other",
                "--keys",
                "bagtest/**",
                "--rate",
                "2",
                "--config",
                str(d.config),
            )
            arrivals: list[float] = []
            msgs: list[Ping] = []
            try:
                while len(msgs) < len(sent):
                    r = await sub.recv(timeout=30)
                    arrivals.append(time.monotonic())
                    assert r.key == "wamrt/other/bagtest/ping"
                    msgs.append(r.msg)
            finally:
                _, err = proc.communicate(timeout=30)
            assert proc.returncode == 0, err
            return msgs, arrivals, err

    msgs, arrivals, err = asyncio.run(play())
    assert msgs == sent
    gaps = [b - a for a, b in itertools.pairwise(arrivals)]
    assert sorted(range(len(gaps)), key=gaps.__getitem__) == sorted(range(len(GAPS_S)), key=GAPS_S.__getitem__)
    assert f"played {len(sent)} messages; 0 bad skipped" in err
    assert d.stop() == 0


def test_a_killed_recorder_leaves_its_complete_chunks(start_daemon, tmp_path: Path) -> None:
    d = start_daemon()
    out = tmp_path / "crashed.mcap"
    rec = _start_recorder(d, out, "--chunk-seconds", "0.1")
    sent = asyncio.run(_send_pings(d, out))  # returns once every ping is in a complete chunk
    before = len(_readable(out))
    rec.send_signal(signal.SIGKILL)
    rec.wait(10)

    # The mcap library's own streaming reader gets every message of the complete chunks, then meets the end.
    count = 0
    with out.open("rb") as f, pytest.raises(Exception):  # noqa: B017 (the library's end-of-file error)
        for record in StreamReader(f).records:
            count += type(record).__name__ == "Message"
    assert count >= before >= len(sent)
    reader = BagReader(out)
    assert len(list(reader.messages())) >= before and not reader.complete and reader.problem
    assert not reader.locked  # its recorder is gone

    info = _wamrt("bag", "info", str(out))
    assert info.returncode == 0, info.stderr
    assert "status:    INCOMPLETE:" in info.stdout and "did not finish it" in info.stdout
    doc = json.loads(_wamrt("bag", "info", str(out), "--json").stdout)
    assert doc["complete"] is False and doc["messages"] >= before

    async def play() -> tuple[list[Ping], str]:
        async with await _bus(d) as bus:
            sub = bus.subscribe(KEY, Ping)
            proc = _start("bag", "play", str(out), "--keys", "bagtest/**", "--rate", "20", "--config", str(d.config))
            msgs = [(await sub.recv(timeout=30)).msg for _ in sent]
            _, err = proc.communicate(timeout=30)
            assert proc.returncode == 0, err
            return msgs, err

    msgs, err = asyncio.run(play())
    assert msgs == sent
    (warning,) = [line for line in err.splitlines() if "incomplete" in line]
    assert "played up to its last complete chunk" in warning
    assert d.stop() == 0


def _bad_file(path: Path) -> None:
    """A recording of three pings on one channel, the second not a valid Ping."""
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("wamrt.Ping", "jsonschema", json_schema(Ping))
        channel = w.register_channel(KEY, "json", schema)
        for i, data in enumerate(
            [b'{"type":"Ping","seq":1}', b'{"type":"Ping","seq":"x"}', b'{"type":"Ping","seq":3}']
        ):
            w.add_message(channel, log_time=1_000_000 * (i + 1), data=data, publish_time=0)
        w.finish()


def test_play_skips_bad_messages_with_one_warning(start_daemon, tmp_path: Path) -> None:
    d = start_daemon()
    bad = tmp_path / "bad.mcap"
    _bad_file(bad)

    async def play() -> tuple[list[int], str]:
        async with await _bus(d) as bus:
            sub = bus.subscribe(KEY, Ping)
            proc = _start("bag", "play", str(bad), "--config", str(d.config))
            seqs = [(await sub.recv(timeout=30)).msg.seq for _ in range(2)]
            _, err = proc.communicate(timeout=30)
            assert proc.returncode == 0, err
            return seqs, err

    seqs, err = asyncio.run(play())
    assert seqs == [1, 3]
    assert len([line for line in err.splitlines() if "skipped a message" in line]) == 1
    assert "not a valid wamrt.Ping" in err and "played 2 messages; 1 bad skipped" in err
    assert d.stop() == 0


def test_bad_input_is_one_line(tmp_path: Path) -> None:
    not_mcap = tmp_path / "notes.txt"
    not_mcap.write_text("not a recording\n")
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"keep me")
    nowhere = ["--connect", "tcp/127.0.0.1:1"]
    cases = [
        (("bag", "info", str(not_mcap)), "not an MCAP file"),
        (("bag", "play", str(not_mcap), *nowhere), "not an MCAP file"),
        (("bag", "info", str(tmp_path / "missing.mcap")), "no such file"),
        (("bag", "play", str(tmp_path / "missing.mcap"), *nowhere), "no such file"),
        (("bag", "info", str(tmp_path)), "not a regular file"),
        (("bag", "record", "-o", str(existing), *nowhere), "exists already (give --force"),
        (("bag", "record", "-o", str(tmp_path / "no" / "dir.mcap"), *nowhere), "does not exist (create it first)"),
        (("bag", "record", "wamrt/**", "wamrt/test/x", "-o", str(tmp_path / "n.mcap"), *nowhere), None),
        (("bag", "record", "a/*/c", "a/b/*", "-o", str(tmp_path / "n.mcap"), *nowhere), "overlap"),
        (("bag", "play", str(not_mcap), "--rate", "0"), "--rate: expected a finite number > 0"),
    ]
    for argv, said in cases:
        r = _wamrt(*argv)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and "Traceback" not in r.stderr, (argv, r.stderr)
        if said is None:  # an included expression is dropped: the error is the unreachable daemon
            assert "cannot open a zenoh session" in r.stderr, r.stderr
            continue
        assert len(lines) == 1 and lines[0].startswith("wamrt: error:") and said in lines[0], (argv, r.stderr)
    assert existing.read_bytes() == b"keep me"
    assert not (tmp_path / "n.mcap").exists()


def test_force_replaces_and_the_writer_refuses_an_existing_file(tmp_path: Path) -> None:
    from wamrt.bag import BagError

    p = tmp_path / "x.mcap"
    p.write_bytes(b"old")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(p, {})
    w = BagWriter(p, {"rig": "r"}, force=True)
    assert BagReader(p).check() is None
    reader = BagReader(p)
    assert list(reader.messages()) == [] and reader.locked and not reader.complete  # being recorded
    w.finish()
    reader = BagReader(p)
    assert list(reader.messages()) == [] and reader.complete and not reader.locked
    assert reader.metadata["wamrt"] == {"rig": "r"}


def _frame(i: int, raised: bool = False) -> SkeletonFrame:
    joint = SkeletonJoint(x=0.1 * i, y=0.0, z=2.0)
    return SkeletonFrame(
        source="synthetic", frame=i, stamp=100.0 + i, joints={"right_hand": joint}, right_hand_raised=raised
    )


def test_mcap_skeleton_source_replays_frames_and_gestures(tmp_path: Path) -> None:
    p = tmp_path / "skeleton.mcap"
    w = BagWriter(p, {"rig": "test"})
    t0 = 1_700_000_000_000_000_000
    frames = [_frame(i, raised=i >= 2) for i in range(4)]
    gesture = GestureEvent(source="synthetic", gesture="right_hand_raised", frame=2, stamp=102.0)
    for i, f in enumerate(frames):
        w.add("wamrt/test/skeleton/frame", f, msgspec.json.encode(f), t0 + i * 100_000_000)
        if i == 2:
            w.add("wamrt/test/skeleton/gesture", gesture, msgspec.json.encode(gesture), t0 + i * 100_000_000 + 1)
    w.add("wamrt/test/alive/x/state", NodeState(node="x", kind="k"), b'{"type":"NodeState","node":"x","kind":"k"}', t0)
    w.finish()

    src = open_source(SOURCE, {"file": str(p), "speed": 2.0})
    assert src.rate_hz == pytest.approx(10.0) and src.source_id == f"mcap:{p}"
    played: list[Any] = []
    t = 0.0
    while not src.finished:
        frame, events = src.step(t)
        played += ([frame] if frame else []) + events
        t += 0.01
    assert [type(m).__name__ for m in played] == ["SkeletonFrame"] * 3 + ["GestureEvent", "SkeletonFrame"]
    assert [m.frame for m in played] == [0, 1, 2, 2, 3] and all(m.source == f"mcap:{p}" for m in played)
    assert played[0].stamp == 100.0 and played[-1].joints == frames[-1].joints
    assert t == pytest.approx(0.15, abs=0.02)  # 0.3 s recorded, played at rate 2

    looping = open_source(SOURCE, {"file": str(p), "loop": True})
    seen = [looping.step(k * 0.05)[0] for k in range(40)]
    assert not looping.finished and sum(f is not None and f.frame == 0 for f in seen) >= 2

    with pytest.raises(Exception, match="speed"):
        open_source(SOURCE, {"file": str(p), "speed": 0})
    empty = tmp_path / "empty.mcap"
    BagWriter(empty, {}).finish()
    with pytest.raises(Exception, match="no skeleton frames"):
        open_source(SOURCE, {"file": str(empty)})
