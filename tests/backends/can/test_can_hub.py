"""The in-process hub: fan-out without echo to the sender, thread safety, the bit-budget limiter."""

from __future__ import annotations

import logging
import threading

import can
import pytest
from backends.can.can_helpers import key, std, until

from wamrt.backends.can.accounting import transmit_complete
from wamrt.backends.can.hub import CanHub


def test_every_participant_but_the_sender_gets_a_stamped_copy() -> None:
    hub = CanHub("armbus")
    a, b, c = [], [], []
    att_a, att_b = hub.attach(a.append), hub.attach(b.append)
    hub.attach(c.append)
    sent = std(0x123, b"\x01\x02")
    assert att_a.send(sent)
    assert a == [] and [key(m) for m in b] == [key(m) for m in c] == [key(sent)]
    assert b[0] is c[0] and b[0] is not sent and b[0].channel == "armbus" and b[0].timestamp > 0
    assert sent.timestamp == 0.0 and sent.channel is None  # the sender's message is left alone
    att_b.detach()
    hub.send(std(0x124))  # no origin: everyone attached gets it
    assert [m.arbitration_id for m in a] == [0x124] and len(b) == 1 and len(c) == 2


def test_a_failing_participant_does_not_stop_delivery(caplog: pytest.LogCaptureFixture) -> None:
    hub = CanHub()
    got: list[can.Message] = []

    def broken(msg: can.Message) -> None:
        raise RuntimeError("boom")

    hub.attach(broken)
    hub.attach(got.append)
    with caplog.at_level(logging.WARNING, logger="wamrt.backends.can.hub"):
        hub.send(std(0x1))
    assert len(got) == 1 and "failed" in caplog.text


def test_a_participant_may_reply_from_its_callback() -> None:
    hub = CanHub()
    host: list[can.Message] = []
    host_att = hub.attach(host.append)

    def echo(msg: can.Message) -> None:
        echo_att.send(std(msg.arbitration_id + 1, msg.data))

    echo_att = hub.attach(echo)
    host_att.send(std(0x10, b"\xaa"))
    assert [key(m) for m in host] == [(0x11, False, b"\xaa")]


def test_sends_from_many_threads_are_all_delivered() -> None:
    hub = CanHub()
    got: list[can.Message] = []
    hub.attach(got.append)

    def sender(base: int) -> None:
        att = hub.attach(lambda m: None)
        for i in range(500):
            att.send(std(base + (i % 8)))

    threads = [threading.Thread(target=sender, args=(0x100 * (n + 1),)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 2000 and hub.load().frames == 2000


class FakeClock:
    def __init__(self, now: float = 100.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


async def test_limiter_adds_no_delay_on_an_idle_bus() -> None:
    clock = FakeClock()
    hub = CanHub(limit=True, clock=clock)
    got: list[can.Message] = []
    hub.attach(got.append)
    for i in range(3):
        hub.send(std(i, bytes(8)))
        assert len(got) == i + 1  # delivered within send()
        clock.now += 0.001  # 1 ms apart: the 111-bit frame (111 us) is long gone
    assert hub.load().delayed == 0 and hub.backlog == []


async def test_strict_limiter_delivers_at_transmit_complete_times_when_saturated() -> None:
    clock = FakeClock(100.0)
    hub = CanHub(limit=True, slack=0.0, clock=clock)
    got: list[can.Message] = []
    hub.attach(got.append)
    frames = [std(i, bytes(8)) for i in range(4)]
    for f in frames:
        hub.send(f)  # all offered at t = 100.0: only the first finds the bus idle
    assert [m.arbitration_id for m in got] == [0]
    expected, free_at = [], transmit_complete(float("-inf"), 100.0, frames[0])
    for f in frames[1:]:
        free_at = transmit_complete(free_at, 100.0, f)
        expected.append(free_at)
    assert expected == pytest.approx([100.000222, 100.000333, 100.000444], abs=1e-9)
    assert hub.backlog == pytest.approx(expected, abs=1e-9)
    clock.now = 100.00035  # frames 1 and 2 have completed, frame 3 has not
    await until(lambda: len(got) == 3)
    assert hub.backlog == pytest.approx([100.000444], abs=1e-9)
    clock.now = 100.001
    await until(lambda: len(got) == 4)
    assert [m.arbitration_id for m in got] == [0, 1, 2, 3]  # bus order kept
    load = hub.load()
    assert load.delayed == 3 and load.frames == 4 and load.max_delay == pytest.approx(444e-6, abs=1e-9)


async def test_request_and_immediate_reply_pass_at_once_on_an_idle_bus() -> None:
    hub = CanHub(limit=True, clock=FakeClock())  # default slack: 1 ms of bus time
    host: list[can.Message] = []
    host_att = hub.attach(host.append)

    def answer(msg: can.Message) -> None:
        if msg.arbitration_id == 0x404:
            for _ in range(7):
                pucks.send(std(0x403, bytes(3)))

    pucks = hub.attach(answer)
    host_att.send(std(0x404, b"\x00"))  # a WAM position request and 7 replies: 552 bits, all within 1 ms
    assert len(host) == 7 and hub.load().delayed == 0 and hub.backlog == []


async def test_slack_lets_a_short_burst_through_and_holds_the_rest() -> None:
    clock = FakeClock(100.0)
    hub = CanHub(limit=True, clock=clock)
    got: list[can.Message] = []
    hub.attach(got.append)
    for i in range(20):
        hub.send(std(i, bytes(8)))  # frame k completes at 100 + k * 111 us
    assert len(got) == 9  # 9 * 111 us <= 1 ms of slack
    assert hub.backlog[0] == pytest.approx(100.0 + 10 * 111e-6 - 1e-3, abs=1e-9)
    clock.now = 101.0
    await until(lambda: len(got) == 20)
    assert [m.arbitration_id for m in got] == list(range(20)) and hub.load().delayed == 11


async def test_limiter_drops_frames_beyond_the_backlog() -> None:
    hub = CanHub(limit=True, slack=0.0, clock=FakeClock(), max_backlog=2)
    got: list[can.Message] = []
    hub.attach(got.append)
    assert [hub.send(std(i, bytes(8))) for i in range(4)] == [True, True, True, False]
    assert hub.load().dropped == 1 and len(hub.backlog) == 2


async def test_held_frames_go_before_a_later_frame_on_an_idle_bus() -> None:
    clock = FakeClock()
    hub = CanHub(limit=True, slack=0.0, clock=clock)
    got: list[can.Message] = []
    hub.attach(got.append)
    for i in range(3):
        hub.send(std(i, bytes(8)))
    clock.now += 1.0  # the bus is idle again, but the held frames have not been delivered yet
    hub.send(std(9))  # queued behind them (at its own completion time, 47 us on)
    assert [m.arbitration_id for m in got] == [0] and len(hub.backlog) == 3
    clock.now += 0.001
    await until(lambda: len(got) == 4)
    assert [m.arbitration_id for m in got] == [0, 1, 2, 9]


async def test_limiter_takes_frames_from_other_threads() -> None:
    clock = FakeClock()
    hub = CanHub(limit=True, slack=0.0, clock=clock)
    hub.bind()
    got: list[can.Message] = []
    hub.attach(got.append)

    def burst() -> None:
        for i in range(5):
            hub.send(std(i, bytes(8)))

    t = threading.Thread(target=burst)
    t.start()
    t.join()
    assert len(got) == 1 and len(hub.backlog) == 4
    clock.now += 1.0
    await until(lambda: len(got) == 5)
    assert [m.arbitration_id for m in got] == list(range(5))


def test_limiter_without_an_event_loop_delivers_at_once() -> None:
    hub = CanHub(limit=True, clock=FakeClock())
    got: list[can.Message] = []
    hub.attach(got.append)
    for i in range(3):
        hub.send(std(i, bytes(8)))
    assert len(got) == 3
