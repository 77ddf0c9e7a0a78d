"""Recording a hub's traffic through python-can's writers, read back with can.LogReader."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from backends.can.can_helpers import client, ext, key, std, wait_for

from wamrt.backends.can.hub import CanHub
from wamrt.backends.can.recording import HubRecorder
from wamrt.backends.can.socketcand import ThreadedSocketcandServer
from wamrt.errors import WamrtError

FRAMES = [std(0x000), std(0x123, b"\x01"), std(0x7FF, bytes(range(8))), ext(0x1ABCDEF0, b"\xde\xad\xbe")]


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".log.gz"])
def test_recording_reads_back(tmp_path: Path, suffix: str) -> None:
    hub = CanHub("can0")
    host = hub.attach(lambda m: None)
    path = tmp_path / f"traffic{suffix}"
    with HubRecorder(hub, path) as rec:
        for i, f in enumerate(FRAMES):
            (host.send if i % 2 else hub.send)(f)  # from a participant and from no one: both recorded
    assert rec.written == len(FRAMES) and hub.participants == (host,)
    with can.LogReader(path) as reader:
        logged = list(reader)
    assert [key(m) for m in logged] == [key(f) for f in FRAMES]


def test_recording_sees_socketcand_clients_too(tmp_path: Path) -> None:
    path = tmp_path / "clients.blf"
    with ThreadedSocketcandServer() as server:
        rec = HubRecorder(server.hub(), path)
        bus = client(server.port)
        try:
            bus.send(std(0x42, b"\x42"))
            wait_for(lambda: rec.written == 1, what="the client's frame recorded")
            server.hub().send(ext(0x43))
            wait_for(lambda: rec.written == 2, what="two recorded frames")
        finally:
            bus.shutdown()
            rec.close()
    with can.LogReader(path) as reader:
        assert [key(m) for m in reader] == [(0x42, False, b"\x42"), (0x43, True, b"")]


def test_unknown_suffix_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(WamrtError, match="can0"):
        HubRecorder(CanHub(), tmp_path / "x.nosuchformat")
