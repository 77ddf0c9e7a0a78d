"""open_bus for several python-can interfaces, its errors, and SocketCAN vcan when this machine has it."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import pytest
from backends.can.can_helpers import ext, key, std, wait_for
from conftest import free_port

from wamrt.backends.can.socketcand import ThreadedSocketcandServer
from wamrt.backends.can.transport import bus_kwargs, open_bus, vcan_available, vcan_status
from wamrt.config import CanConfig
from wamrt.errors import WamrtError

_channels = itertools.count()


@pytest.fixture
def threaded() -> Iterator[ThreadedSocketcandServer]:
    with ThreadedSocketcandServer() as server:
        yield server


def test_virtual_buses_from_config() -> None:
    cfg = CanConfig(interface="virtual", channel=f"wamrt-transport-{next(_channels)}")
    a, b = open_bus(cfg), open_bus(cfg)
    try:
        a.send(std(0x10, b"\x01"))
        got = b.recv(5)
        assert got is not None and key(got) == (0x10, False, b"\x01")
    finally:
        a.shutdown()
        b.shutdown()


def test_socketcand_bus_from_config(threaded: ThreadedSocketcandServer) -> None:
    received = []
    att = threaded.hub().attach(received.append)
    cfg = CanConfig(interface="socketcand", channel="can0", options={"port": threaded.port})
    assert bus_kwargs(cfg) == {
        "bitrate": 1_000_000,
        "host": "127.0.0.1",
        "port": threaded.port,
        "tcp_tune": True,
    }
    bus = open_bus(cfg)
    try:
        bus.send(ext(0x1234567, b"\xaa"))
        wait_for(lambda: len(received) == 1, what="frame at the hub")
        assert key(received[0]) == (0x1234567, True, b"\xaa")
        att.send(std(0x99))
        got = bus.recv(5)
        assert got is not None and got.arbitration_id == 0x99
    finally:
        bus.shutdown()


def test_nobody_listening_is_a_clear_error() -> None:
    port = free_port()
    cfg = CanConfig(interface="socketcand", channel="can0", options={"port": port, "connect_timeout": 1})
    with pytest.raises(WamrtError, match=rf"socketcand:can0.*127\.0\.0\.1:{port}"):
        open_bus(cfg)


def test_a_bus_the_server_does_not_serve_is_a_clear_error(threaded: ThreadedSocketcandServer) -> None:
    cfg = CanConfig(interface="socketcand", channel="can7", options={"port": threaded.port})
    with pytest.raises(WamrtError, match=r"socketcand:can7.*could not open bus"):
        open_bus(cfg)


def test_unknown_interface_and_missing_socketcan_device_are_clear_errors() -> None:
    with pytest.raises(WamrtError, match=r"nosuchiface:can0"):
        open_bus(CanConfig(interface="nosuchiface", channel="can0"))
    with pytest.raises(WamrtError, match=r"socketcan:wamrtnodev0"):
        open_bus(CanConfig(interface="socketcan", channel="wamrtnodev0"))


def test_vcan_status_explains_itself() -> None:
    status = vcan_status("wamrtnodev0")
    assert status is not None and "wamrtnodev0" in status
    assert vcan_available("wamrtnodev0") is False


@pytest.mark.skipif(not vcan_available(), reason=f"SocketCAN vcan0 unavailable: {vcan_status()}")
def test_vcan_round_trip() -> None:
    cfg = CanConfig(interface="socketcan", channel="vcan0")
    a, b = open_bus(cfg), open_bus(cfg)
    try:
        a.send(std(0x321, b"\x01\x02"))
        got = b.recv(5)
        assert got is not None and key(got) == (0x321, False, b"\x01\x02")
    finally:
        a.shutdown()
        b.shutdown()
