"""Frames as ``(can_id, data)`` pairs: the cheap path for code that sends and receives every 2 ms.

python-can's :class:`can.Message` costs about 2 µs to build and its ``BusABC.recv`` runs filter logic in
Python on every frame; at 500 Hz with ten frames a cycle that is a measurable share of the driver's
budget. wamrt's own interfaces (:mod:`.hubbus` in one process, :mod:`.socketcand_client` across
processes) implement :class:`RawFrames` natively; :func:`raw_frames` wraps any other python-can bus
(``socketcan`` on a real arm, ``pcan``, ...) behind the same three methods, so the driver has one path.

A received frame the WAM bus never carries as data (an error frame, a remote frame, an extended ID)
comes back with ``can_id = NOT_DATA``: it still proves the link is alive, but carries nothing to use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import can

NOT_DATA = -1  # can_id of a received error, remote or extended frame
Frame = tuple[int, bytes]


@runtime_checkable
class RawFrames(Protocol):
    """Send and receive 11-bit data frames without :class:`can.Message` objects.

    ``send_raw`` and ``send_raw_many`` raise :class:`can.CanError` (or ``OSError`` for a dead socket) like
    python-can's ``send``; ``recv_raw`` returns None when nothing came within *timeout* seconds.
    """

    def send_raw(self, can_id: int, data: bytes) -> None: ...

    def send_raw_many(self, frames: Sequence[Frame]) -> None: ...

    def recv_raw(self, timeout: float) -> Frame | None: ...


def message_frame(msg: can.Message) -> Frame:
    """A received python-can message as a frame (``NOT_DATA`` for what is not an 11-bit data frame)."""
    if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
        return NOT_DATA, b""
    return msg.arbitration_id, bytes(msg.data)


def frame_message(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


class MessageFrames:
    """:class:`RawFrames` over any python-can bus, through its ordinary ``send``/``recv``."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def send_raw(self, can_id: int, data: bytes) -> None:
        self.bus.send(frame_message(can_id, data))

    def send_raw_many(self, frames: Sequence[Frame]) -> None:
        for can_id, data in frames:
            self.bus.send(frame_message(can_id, data))

    def recv_raw(self, timeout: float) -> Frame | None:
        msg = self.bus.recv(timeout)
        return None if msg is None else message_frame(msg)


def raw_frames(bus: can.BusABC) -> RawFrames:
    """*bus* itself where it speaks :class:`RawFrames`, else a :class:`MessageFrames` adapter around it."""
    return bus if isinstance(bus, RawFrames) else MessageFrames(bus)
