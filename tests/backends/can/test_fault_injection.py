"""Frames lost or damaged on the hub at set rates: seeded, counted, damaged frames arrive as error frames."""

from __future__ import annotations

import can
import pytest

from wamrt.backends.can.hub import CanHub, FaultInjection


def test_rates_and_error_frames() -> None:
    hub = CanHub("can0", faults=FaultInjection(loss=0.1, corrupt=0.05, seed=7))
    got: list[can.Message] = []
    hub.attach(got.append)
    sender = hub.attach(lambda m: None)
    for i in range(10_000):
        sender.send(can.Message(arbitration_id=0x403, data=bytes([i & 0xFF, 0, 0]), is_extended_id=False))
    f = hub.faults
    assert f is not None and 800 < f.lost < 1200 and 350 < f.corrupted < 650
    errors = [m for m in got if m.is_error_frame]
    assert len(errors) == f.corrupted and len(got) == 10_000 - f.lost
    assert all(not m.data for m in errors)  # a damaged frame carries no (wrong) data


def test_same_seed_same_faults() -> None:
    a, b = FaultInjection(0.3, 0.1, seed=1), FaultInjection(0.3, 0.1, seed=1)
    msg = can.Message(arbitration_id=1, data=b"\x05", is_extended_id=False)
    assert [a.apply(msg) is None for _ in range(200)] == [b.apply(msg) is None for _ in range(200)]


def test_rates_are_checked() -> None:
    with pytest.raises(ValueError, match="fault rates"):
        FaultInjection(loss=1.5)
