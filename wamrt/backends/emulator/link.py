"""Binding an :class:`EmulatedArm` to a python-can bus: a reader thread and a clock thread.

The reader hands every received frame to the arm at once (replies go out from the same thread, so a
GET is answered in well under a millisecond); the clock advances the plant and runs the safety
module's time-driven checks every millisecond, also when the bus is silent.
"""

from __future__ import annotations

import logging
import threading
import time

import can

from wamrt.backends.emulator.arm import EmulatedArm

log = logging.getLogger("wamrt.emulator")


class BusLink:
    """Runs *arm* on *bus* until :meth:`close`. Use as a context manager."""

    def __init__(self, arm: EmulatedArm, bus: can.BusABC, tick_period: float = 1e-3) -> None:
        self.arm = arm
        self.bus = bus
        self.tick_period = tick_period
        self.errors = 0
        self._stop = threading.Event()
        arm.send = self._send
        self._threads = [
            threading.Thread(target=self._read, name="emulator-can-reader", daemon=True),
            threading.Thread(target=self._clock, name="emulator-clock", daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _send(self, can_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        except can.CanError as err:
            self.errors += 1
            log.warning("emulator could not send %03X: %s", can_id, err)

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except can.CanError as err:
                self.errors += 1
                log.warning("emulator CAN receive failed: %s", err)
                continue
            if msg is None or msg.is_error_frame or msg.is_remote_frame:
                continue
            if msg.is_extended_id:  # the WAM bus is 11-bit only (§1); a real puck never sees these
                continue
            self.arm.on_frame(msg.arbitration_id, bytes(msg.data))

    def _clock(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            self.arm.tick()
            deadline += self.tick_period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                deadline = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)

    def __enter__(self) -> BusLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
