"""Frames lost, damaged or delayed on the hub at set rates: seeded, counted, damaged frames arrive as error
frames, delayed ones late and overtaken."""

from __future__ import annotations

import threading
import time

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
    assert [a.apply(msg)[0] is None for _ in range(200)] == [b.apply(msg)[0] is None for _ in range(200)]


def test_rates_are_checked() -> None:
    with pytest.raises(ValueError, match="fault rates"):
        FaultInjection(loss=1.5)


def test_rates_must_not_sum_above_one() -> None:
    with pytest.raises(ValueError, match="sum to at most 1"):
        FaultInjection(loss=0.6, delay=0.6)


def test_delayed_frames_arrive_late_and_are_overtaken() -> None:
    hub = CanHub("can0", faults=FaultInjection(delay=0.2, delay_s=0.02, seed=3))
    got: list[tuple[float, int]] = []
    done = threading.Event()

    def receive(m: can.Message) -> None:
        got.append((time.monotonic(), m.data[0]))
        if len(got) == 100:
            done.set()

    hub.attach(receive)
    sender = hub.attach(lambda m: None)
    sent: dict[int, float] = {}
    for i in range(100):
        sent[i] = time.monotonic()
        sender.send(can.Message(arbitration_id=0x403, data=bytes([i]), is_extended_id=False))
    assert done.wait(5), f"only {len(got)} of 100 frames arrived"
    f = hub.faults
    assert f is not None and 5 < f.delayed < 40
    late = {i for t, i in got if t - sent[i] >= 0.02}
    assert len(late) == f.delayed  # exactly the delayed frames came late, by at least the delay
    order = [i for _, i in got]
    assert sorted(order) == list(range(100)) and order != list(range(100))  # none lost; some overtaken
