"""An emulated arm on a python-can ``virtual`` bus in this process, and a scripted host on the same bus."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator

import can
import pytest
from helpers.scripted_host import ScriptedHost

from wamrt.backends.emulator.arm import EmulatedArm
from wamrt.backends.emulator.link import BusLink

_channels = itertools.count()


@pytest.fixture
def rig() -> Iterator[Callable[..., tuple[EmulatedArm, ScriptedHost]]]:
    opened: list[tuple[BusLink, can.BusABC, can.BusABC]] = []

    def make(**arm_kwargs: object) -> tuple[EmulatedArm, ScriptedHost]:
        channel = f"wam-test-{next(_channels)}"
        arm_bus = can.Bus(interface="virtual", channel=channel)
        host_bus = can.Bus(interface="virtual", channel=channel)
        # The scripted host is no real-time loop: a loaded machine may pause it for more than the module's
        # 50 ms heartbeat, so these rigs allow 0.3 s unless a test says otherwise.
        arm_kwargs.setdefault("heartbeat_timeout", 0.3)
        arm = EmulatedArm(**arm_kwargs)  # type: ignore[arg-type]
        link = BusLink(arm, arm_bus)
        opened.append((link, arm_bus, host_bus))
        return arm, ScriptedHost(host_bus)

    yield make
    for link, arm_bus, host_bus in opened:
        link.close()
        arm_bus.shutdown()
        host_bus.shutdown()
