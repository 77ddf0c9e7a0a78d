"""The socketcand server with real python-can clients, raw TCP clients and client processes on 127.0.0.1."""

from __future__ import annotations

import asyncio
import json
import logging
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path

import can
import pytest
from backends.can.can_helpers import client, client_rx_queues, ext, key, peer_command, std, until, wait_for

from wamrt.backends.can.hub import CanHub
from wamrt.backends.can.socketcand import SocketcandServer, ThreadedSocketcandServer


@pytest.fixture
def threaded() -> Iterator[ThreadedSocketcandServer]:
    with ThreadedSocketcandServer(buses=("can0", "can1")) as server:
        yield server


@pytest.fixture
async def server() -> AsyncIterator[SocketcandServer]:
    async with SocketcandServer() as srv:
        yield srv


class RawClient:
    """A bare TCP client speaking the protocol by hand."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def connect(cls, port: int) -> RawClient:
        c = cls(*await asyncio.open_connection("127.0.0.1", port))
        assert await c.read() == "< hi >"
        return c

    async def read(self, timeout: float = 5.0) -> str:
        async with asyncio.timeout(timeout):
            data = await self.reader.readuntil(b">")
        return data.decode().strip()

    async def ask(self, command: str) -> str:
        self.writer.write(command.encode())
        return await self.read()

    async def close(self) -> None:
        self.writer.close()
        await self.writer.wait_closed()


async def test_python_can_client_and_in_process_participant_exchange_frames(server: SocketcandServer) -> None:
    got: list[can.Message] = []
    att = server.hub().attach(got.append)
    bus = await asyncio.to_thread(client, server.port)  # python-can blocks: keep it off the server's loop
    try:
        att.send(std(0x321, b"\x09"))  # right after the handshake: held for the rawmode delay, not lost
        bus.send(std(0x123, b"\x01\x02\x03"))
        await until(lambda: len(got) == 1)
        assert key(got[0]) == (0x123, False, b"\x01\x02\x03") and got[0].channel == "can0"
        reply = await asyncio.to_thread(bus.recv, 5)
        assert reply is not None and key(reply) == (0x321, False, b"\x09")
        assert server.clients("can0") == 1
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    "msg",
    [
        std(0x000),
        std(0x005, b"\xff"),
        std(0x7FF, bytes(range(8))),
        ext(0x00000001, b"\x00"),
        ext(0x1FFFFFFF, bytes(8)),
    ],
    ids=["std-0", "std-5", "std-7ff", "ext-1", "ext-max"],
)
def test_ids_and_payloads_round_trip(threaded: ThreadedSocketcandServer, msg: can.Message) -> None:
    got: list[can.Message] = []
    att = threaded.hub().attach(got.append)
    bus = client(threaded.port)
    try:
        bus.send(msg)
        wait_for(lambda: len(got) == 1, what="frame at the hub")
        assert key(got[0]) == key(msg)
        att.send(msg)  # from a thread that is not the server's loop: the call_soon_threadsafe path
        back = bus.recv(5)
        assert back is not None and key(back) == key(msg)
    finally:
        bus.shutdown()


def test_sender_does_not_see_its_own_frame_and_buses_are_separate(threaded: ThreadedSocketcandServer) -> None:
    a, b, other = client(threaded.port), client(threaded.port), client(threaded.port, "can1")
    try:
        a.send(std(0x1, b"\x01"))
        got = b.recv(5)
        assert got is not None and key(got) == (0x1, False, b"\x01")
        b.send(std(0x2, b"\x02"))
        got = a.recv(5)  # the first frame a sees is b's: its own never came back
        assert got is not None and key(got) == (0x2, False, b"\x02")
        threaded.hub("can1").send(std(0x3))
        got = other.recv(5)  # can1 saw neither of the can0 frames
        assert got is not None and got.arbitration_id == 0x3
    finally:
        for bus in (a, b, other):
            bus.shutdown()


def test_two_client_processes_exchange_frames(threaded: ThreadedSocketcandServer) -> None:
    seen: list[can.Message] = []
    threaded.hub().attach(seen.append)
    count = 50
    echo = subprocess.Popen(peer_command("echo", threaded.port, count), stdout=subprocess.PIPE, text=True)
    try:
        assert echo.stdout is not None and echo.stdout.readline().strip() == "ready"
        ping = subprocess.run(
            peer_command("ping", threaded.port, count), capture_output=True, text=True, timeout=30, check=True
        )
        answers = json.loads(ping.stdout)["answers"]
        assert answers == [[0x101, seq.to_bytes(2, "big").hex()] for seq in range(count)]
        assert echo.wait(10) == 0
        assert len(seen) == 2 * count  # the hub's own participant saw both directions
    finally:
        if echo.poll() is None:
            echo.kill()
            echo.wait()


def test_can_logger_records_a_candump_log(threaded: ThreadedSocketcandServer, tmp_path: Path) -> None:
    path = tmp_path / "capture.log"
    cmd = [sys.executable, "-m", "can.logger", "-i", "socketcand", "-c", "can0", "-f", str(path)]
    cmd += ["--bus-kwargs", "host=127.0.0.1", f"port={threaded.port}"]
    logger = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: threaded.clients("can0") == 1, timeout=15, what="can.logger to connect")
        frames = [std(0x100 + i, bytes([i] * (i % 9))) for i in range(10)] + [ext(0x1ABCDE00, b"\xbe\xef")]
        hub = threaded.hub()
        for f in frames:
            hub.send(f)
        # can.logger writes its file only when it stops, on SIGINT: first let it read everything we sent
        wait_for(lambda: client_rx_queues(threaded.port) == [0], what="can.logger to read the frames")
        time.sleep(0.2)
        logger.send_signal(signal.SIGINT)
        try:
            rc = logger.wait(15)
        except subprocess.TimeoutExpired:  # seen once in CI: the logger went on after SIGINT; ask again
            logger.send_signal(signal.SIGINT)
            rc = logger.wait(15)
        assert rc == 0, logger.stderr.read() if logger.stderr else ""
    finally:
        if logger.poll() is None:
            logger.kill()
            logger.wait()
    with can.LogReader(path) as reader:
        logged = list(reader)
    assert [key(m) for m in logged] == [key(f) for f in frames]
    assert {m.channel for m in logged} == {"can0"}


async def test_malformed_commands_get_errors_and_the_connection_keeps_working(
    server: SocketcandServer, caplog: pytest.LogCaptureFixture
) -> None:
    got: list[can.Message] = []
    server.hub().attach(got.append)
    c = await RawClient.connect(server.port)
    caplog.set_level(logging.WARNING, logger="wamrt.backends.can.socketcand")
    try:
        assert (await c.ask("< send 123 1 AA >")).startswith("< error ")  # no bus open yet
        assert await c.ask("< open can0 >") == "< ok >"
        for bad in [
            "< frobnicate >",
            "< send >",
            "< send XYZ 1 00 >",
            "< send 123 2 01 >",
            "< send 800 0 >",
            "< send 123 9 0 0 0 0 0 0 0 0 0 >",
            "< send 123 1 100 >",
            "< send 123456789 0 >",
            "< add 1 0 123 1 00 >",
            "< >",
            "junk outside brackets",
            "< open can0 >",
        ]:
            answer = await c.ask(bad)
            assert answer.startswith("< error ") and answer.endswith(" >"), (bad, answer)
        assert await c.ask("< echo >") == "< echo >"
        c.writer.write(b"< send 12 2 a b >")  # lower-case, unpadded, as python-can writes bytes
        await until(lambda: len(got) == 1)
        assert key(got[0]) == (0x012, False, b"\x0a\x0b")
        assert await c.ask("< rawmode >") == "< ok >"
        server.hub().send(ext(0x1ABCDEF0, b"\x01\x02"))
        frame = await c.read()
        assert frame.startswith("< frame 1ABCDEF0 ") and frame.endswith(" 0102 >")
        assert "socketcand client" in caplog.text
    finally:
        await c.close()


async def test_commands_split_across_segments_and_zero_length_frames(server: SocketcandServer) -> None:
    got: list[can.Message] = []
    server.hub().attach(got.append)
    c = await RawClient.connect(server.port)
    try:
        assert await c.ask("< open can0 >") == "< ok >"
        for part in (b"< se", b"nd 7FF 0  >< send 00000", b"042 1 ff >"):
            c.writer.write(part)
            await c.writer.drain()
            await asyncio.sleep(0.01)
        await until(lambda: len(got) == 2)
        assert [key(m) for m in got] == [(0x7FF, False, b""), (0x42, True, b"\xff")]
        assert await c.ask("< rawmode >") == "< ok >"
        server.hub().send(std(0x7))
        assert (await c.read()).endswith(" >") and (await c.ask("< echo >")) == "< echo >"
    finally:
        await c.close()


async def test_unknown_bus_is_refused(server: SocketcandServer) -> None:
    c = await RawClient.connect(server.port)
    try:
        answer = await c.ask("< open nosuchbus >")
        assert answer.startswith("< error ") and "nosuchbus" in answer
        assert await c.ask("< open can0 >") == "< ok >"  # the connection is still usable
    finally:
        await c.close()
    with pytest.raises(can.CanError, match="error"):
        await asyncio.to_thread(client, server.port, "nosuchbus")


async def test_binds_loopback_only_and_closes_connections() -> None:
    hub = CanHub("arm")
    srv = SocketcandServer(buses={"arm": hub})
    await srv.start()
    assert srv._server is not None
    assert [s.getsockname()[0] for s in srv._server.sockets] == ["127.0.0.1"] and srv.port > 0
    c = await RawClient.connect(srv.port)
    assert await c.ask("< open arm >") == "< ok >"
    assert await c.ask("< rawmode >") == "< ok >"
    await srv.close()
    async with asyncio.timeout(5):
        assert await c.reader.read() == b""  # the server closed the connection
    await c.close()
    assert hub.participants == ()
    await srv.close()  # idempotent


def test_threaded_server_reports_a_port_in_use(threaded: ThreadedSocketcandServer) -> None:
    with pytest.raises(OSError):
        ThreadedSocketcandServer(port=threaded.port).start()
