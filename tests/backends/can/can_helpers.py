"""Helpers shared by the CAN tests, imported as ``backends.can.can_helpers`` (tests/ is on sys.path)."""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can

HERE = Path(__file__).parent
PEER = HERE / "socketcand_peer.py"


def std(ident: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=ident, is_extended_id=False, data=data)


def ext(ident: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=ident, is_extended_id=True, data=data)


def key(msg: can.Message) -> tuple[int, bool, bytes]:
    """What must survive a round trip: ID, ID kind, payload."""
    return msg.arbitration_id, msg.is_extended_id, bytes(msg.data)


def wait_for(cond: Callable[[], bool], timeout: float = 5.0, what: str = "condition") -> None:
    """Poll until *cond* holds (another thread or process makes it true); fail after *timeout*."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.002)


async def until(cond: Callable[[], bool], timeout: float = 5.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.001)


def client(port: int, channel: str = "can0") -> can.BusABC:
    return can.Bus(interface="socketcand", channel=channel, host="127.0.0.1", port=port, tcp_tune=True)


def peer_command(mode: str, port: int, count: int) -> list[str]:
    return [sys.executable, str(PEER), mode, str(port), str(count)]


def client_rx_queues(server_port: int) -> list[int]:
    """Unread bytes in the kernel receive queue of every local TCP socket connected to *server_port*."""
    queues = []
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        remote_port = int(fields[2].split(":")[1], 16)
        if remote_port == server_port and fields[3] == "01":  # ESTABLISHED
            queues.append(int(fields[4].split(":")[1], 16))
    return queues
